"""Two-state RGB-D captures in the ArtGS / MPArt-90 layout: typed data classes, reader and writer.

Layout (``../shared/docs/FORMATS.md``)::

    OBJECT/transforms_{train,test}_{start,end}.json
    OBJECT/{start,end}/{train,test}/rgba/0000.png       8-bit RGBA, alpha = object mask
    OBJECT/{start,end}/{train,test}/depth/0000.png      16-bit z-depth in millimetres, 0 = none
    OBJECT/{start,end}/{train,test}/semantic/0000.npy   optional int H x W part labels, -1 = background
    OBJECT/capture.json                                 optional {"state_frames": "shared" | "separate"}

``state_frames`` says whether the two states' camera poses share one world frame (the default: one
recording, or two already registered) or come from two recordings whose frames are unrelated (a phone
recording each state): then ``twin reconstruct`` registers the end recording to the start one first.

Cameras are returned in twin's convention (OpenCV camera-to-world, see :mod:`twin.camera`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from twin.atomic import atomic_directory, confined
from twin.camera import Camera, opencv_from_opengl, opengl_from_opencv
from twin.errors import CaptureError, is_number, read_json
from twin.imageio import read_png, write_png

STATES = ("start", "end")
SPLITS = ("train", "test")
STATE_TIME = {"start": 0.0, "end": 1.0}
STATE_FRAMES = ("shared", "separate")
CAPTURE_INFO = "capture.json"
ROTATION_TOL = 1e-3  # max |R^T R - I| entry (and last-row error) of a camera-to-world matrix: float32-written poses pass


@dataclass
class View:
    """One posed RGB-D image.

    Attributes:
        rgb: (H,W,3) float32 in [0, 1].
        alpha: (H,W) float32 in [0, 1]; the object mask is ``alpha >= 0.5``.
        depth: (H,W) float32 z-depth in metres; 0 where there is no measurement or no object.
        labels: (H,W) int32 part labels, -1 = background; None when the capture has none.
    """

    name: str
    state: str
    split: str
    camera: Camera
    rgb: np.ndarray
    alpha: np.ndarray
    depth: np.ndarray
    labels: np.ndarray | None = None
    path: Path | None = None

    @property
    def mask(self) -> np.ndarray:
        """(H,W) bool object mask."""
        return self.alpha >= 0.5

    def points(self, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World points (N,3) of the valid depth pixels (optionally within ``mask``) and their (N,2) pixels."""
        return self.camera.backproject(self.depth, mask)


@dataclass
class Capture:
    """Posed RGB-D views of one object in two states, in one world frame.

    Attributes:
        views: ``views[state][split]`` -> list of :class:`View` (``state`` in start/end,
            ``split`` in train/test; a split may be empty).
        root: the folder it was read from, if any.
        meta: extra fields kept from the transforms files.
        state_frames: ``shared`` (both states' poses in one world frame) or ``separate`` (two
            recordings, frames unrelated: the end state must be registered to the start state).
    """

    views: dict[str, dict[str, list[View]]]
    root: Path | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    state_frames: str = "shared"

    def train(self, state: str) -> list[View]:
        return self.views[state]["train"]

    def test(self, state: str) -> list[View]:
        return self.views[state].get("test", [])

    def all_views(self) -> Iterator[View]:
        for state in self.views:
            for split in self.views[state]:
                yield from self.views[state][split]

    @property
    def has_labels(self) -> bool:
        """True when every train view carries part labels."""
        return all(v.labels is not None for s in STATES for v in self.train(s))


# ------------------------------------------------------------------------------------------ reading
def transforms_name(split: str, state: str) -> str:
    return f"transforms_{split}_{state}.json"


def load_capture(root: str | Path, splits: tuple[str, ...] = SPLITS, labels: bool = True) -> Capture:
    """Read a capture folder; every problem raises :class:`CaptureError` naming the file.

    Args:
        root: the OBJECT folder.
        splits: which splits to read; ``train`` is required for both states, ``test`` is optional.
        labels: read ``semantic/*.npy`` where present.
    """
    root = Path(root)
    if not root.is_dir():
        raise CaptureError(root, "no such capture folder")
    views: dict[str, dict[str, list[View]]] = {}
    for state in STATES:
        views[state] = {}
        for split in splits:
            tf = root / transforms_name(split, state)
            if not tf.exists():
                if split == "train":
                    present = sorted(p.name for p in root.glob("transforms_*.json"))
                    raise CaptureError(tf, f"missing: state '{state}' has no {split} views "
                                           f"(found {present or 'no transforms_*.json'})")
                views[state][split] = []
                continue
            views[state][split] = _read_transforms(root, tf, state, split, labels)
            if split == "train" and not any((v.mask & (v.depth > 0)).any() for v in views[state][split]):
                raise CaptureError(tf, "no view shows the object: every image's alpha (object mask) is below 0.5, or "
                                       "there is no depth inside it")
    _check_labels_everywhere(views)
    return Capture(views=views, root=root, state_frames=_read_state_frames(root))


def _read_state_frames(root: Path) -> str:
    info = root / CAPTURE_INFO
    if not info.exists():
        return "shared"
    data = read_json(info, CaptureError)
    frames = data.get("state_frames", "shared") if isinstance(data, dict) else None
    if frames not in STATE_FRAMES:
        raise CaptureError(info, f"expected one of {', '.join(STATE_FRAMES)}, got {frames!r}", "state_frames")
    return frames


def _read_transforms(root: Path, tf: Path, state: str, split: str, labels: bool) -> list[View]:
    data = read_json(tf, CaptureError)
    if not isinstance(data, dict):
        raise CaptureError(tf, "expected a JSON object with 'camera_angle_x' and 'frames'")
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise CaptureError(tf, "missing or empty; expected a list of {file_path, time, transform_matrix}", "frames")
    has_fl = "fl_x" in data or "fl_y" in data
    if has_fl:
        for k in ("fl_x", "fl_y"):
            if not _positive_number(data.get(k)):
                raise CaptureError(tf, f"expected a positive focal length in pixels, got {data.get(k)!r}", k)
    elif "camera_angle_x" not in data:
        raise CaptureError(tf, "missing; expected the horizontal field of view in radians "
                               "(or nerfstudio's fl_x/fl_y)", "camera_angle_x")
    for k in ("camera_angle_x", "camera_angle_y"):
        if k in data and not (_positive_number(data[k]) and data[k] < math.pi):
            raise CaptureError(tf, f"expected a field of view in radians in (0, pi), got {data[k]!r}", k)
    for k in ("cx", "cy"):
        if k in data and not is_number(data[k]):
            raise CaptureError(tf, f"expected the principal point in pixels, got {data[k]!r}", k)
    for k in ("w", "h"):
        if k in data and not (isinstance(data[k], int) and not isinstance(data[k], bool) and data[k] > 0):
            raise CaptureError(tf, f"expected the image {'width' if k == 'w' else 'height'} in pixels, got {data[k]!r}", k)
    out = []
    for i, fr in enumerate(frames):
        fld = f"frames[{i}]"
        if not isinstance(fr, dict) or "file_path" not in fr or "transform_matrix" not in fr:
            raise CaptureError(tf, "expected an object with 'file_path' and 'transform_matrix'", fld)
        try:
            M = np.asarray(fr["transform_matrix"], dtype=np.float64)
        except (TypeError, ValueError):
            M = np.zeros(0)
        if M.shape != (4, 4) or not np.all(np.isfinite(M)):
            raise CaptureError(tf, "expected a 4x4 matrix of numbers", f"{fld}.transform_matrix")
        R = M[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOL or np.linalg.det(R) < 0:
            raise CaptureError(tf, "the rotation part is not a rotation (expected orthonormal columns and "
                                   "determinant +1: no scale, shear or mirror)", f"{fld}.transform_matrix")
        if np.abs(M[3] - [0, 0, 0, 1]).max() > ROTATION_TOL:
            raise CaptureError(tf, "expected the last row to be [0, 0, 0, 1]", f"{fld}.transform_matrix")
        if not isinstance(fr["file_path"], str) or not fr["file_path"]:
            raise CaptureError(tf, "expected a relative image path", f"{fld}.file_path")
        rgba_path = _resolve(root, tf, fld, fr["file_path"])
        view = _read_view(root, tf, fld, rgba_path, state, split, labels)
        c2w = opencv_from_opengl(M)
        H, W = view.rgb.shape[:2]
        if data.get("w", W) != W or data.get("h", H) != H:
            raise CaptureError(rgba_path, f"image is {W}x{H} but {tf.name} states {data.get('w', W)}x{data.get('h', H)} (w x h)")
        if has_fl:
            K = np.array([[data["fl_x"], 0, data.get("cx", W / 2)], [0, data["fl_y"], data.get("cy", H / 2)], [0, 0, 1]],
                         dtype=np.float64)
            view.camera = Camera(K=K, c2w=c2w, width=W, height=H)
        else:
            ay = data.get("camera_angle_y")
            view.camera = Camera.from_fov(float(data["camera_angle_x"]), None if ay is None else float(ay), W, H, c2w)
        out.append(view)
    return out


def _positive_number(v: Any) -> bool:
    return is_number(v) and v > 0


def _resolve(root: Path, tf: Path, fld: str, file_path: str) -> Path:
    """The image a frame names, which must lie inside the capture folder (no absolute path, no '..' out of
    it, no symlink leading out)."""
    p = Path(file_path)
    if p.suffix.lower() != ".png":
        p = p.with_name(p.name + ".png")  # NeRF-style paths often omit the extension
    if p.is_absolute():
        raise CaptureError(tf, f"{file_path!r} is absolute; expected a path relative to the capture folder",
                           f"{fld}.file_path")
    full = confined(root, p)
    if full is None:
        raise CaptureError(tf, f"{file_path!r} leads outside the capture folder", f"{fld}.file_path")
    return full


def _inside(root: Path, path: Path) -> Path:
    """``path`` (a depth or label file beside an image) if it stays inside the capture folder."""
    if confined(root, path) is None:
        raise CaptureError(path, "leads outside the capture folder (a symlink?); captures are read from their own folder")
    return path


def _sibling(rgba_path: Path, kind: str, suffix: str) -> Path:
    """``.../rgba/0000.png`` -> ``.../{kind}/0000{suffix}``."""
    return rgba_path.parent.parent / kind / (rgba_path.stem + suffix)


def _read_view(root: Path, tf: Path, fld: str, rgba_path: Path, state: str, split: str, labels: bool) -> View:
    if not rgba_path.exists():
        raise CaptureError(rgba_path, f"image listed in {tf.name} ({fld}.file_path) does not exist")
    rgba = read_png(rgba_path, CaptureError)
    if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] not in (3, 4):
        raise CaptureError(rgba_path, f"expected an 8-bit RGBA image, got {rgba.dtype} with shape {rgba.shape}")
    H, W = rgba.shape[:2]
    depth_path = _inside(root, _sibling(rgba_path, "depth", ".png"))
    if not depth_path.exists():
        raise CaptureError(depth_path, "missing depth image for " + str(rgba_path.relative_to(root.resolve())))
    depth_raw = read_png(depth_path, CaptureError)
    if depth_raw.ndim == 3:
        raise CaptureError(depth_path, f"expected a single-channel 16-bit depth PNG, got {depth_raw.shape[2]} channels")
    if depth_raw.dtype != np.uint16:
        raise CaptureError(depth_path, f"expected 16-bit millimetre depth, got {depth_raw.dtype}")
    if depth_raw.shape != (H, W):
        raise CaptureError(depth_path, f"size {depth_raw.shape[1]}x{depth_raw.shape[0]} does not match the "
                                       f"RGBA image {rgba_path.name} ({W}x{H})")
    if not depth_raw.any():
        raise CaptureError(depth_path, "depth is zero everywhere (no measurement at all)")
    rgb = rgba[..., :3].astype(np.float32) / 255.0
    depth = depth_raw.astype(np.float32) / 1000.0
    alpha = rgba[..., 3].astype(np.float32) / 255.0 if rgba.shape[2] == 4 else (depth > 0).astype(np.float32)
    depth[alpha < 0.5] = 0.0
    lab = None
    sem_path = _sibling(rgba_path, "semantic", ".npy")
    if labels and sem_path.exists():
        _inside(root, sem_path)
        try:
            lab = np.load(sem_path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - numpy raises several types for corrupt files
            raise CaptureError(sem_path, f"cannot read part labels: {exc}") from None
        if lab.shape != (H, W):
            raise CaptureError(sem_path, f"shape {lab.shape} does not match the RGBA image ({H}, {W})")
        if not np.issubdtype(lab.dtype, np.integer):
            raise CaptureError(sem_path, f"expected integer part labels (-1 = background), got {lab.dtype}")
        lab = lab.astype(np.int32)
    dummy = Camera(K=np.eye(3), c2w=np.eye(4), width=W, height=H)
    return View(name=rgba_path.stem, state=state, split=split, camera=dummy, rgb=rgb, alpha=alpha, depth=depth,
                labels=lab, path=rgba_path)


def _check_labels_everywhere(views: dict[str, dict[str, list[View]]]) -> None:
    train = [v for s in STATES for v in views[s].get("train", [])]
    with_labels = [v for v in train if v.labels is not None]
    if with_labels and len(with_labels) != len(train):
        missing = next(v for v in train if v.labels is None)
        raise CaptureError(_sibling(missing.path, "semantic", ".npy"),
                           "missing: some train views have part labels and this one has none")


# ------------------------------------------------------------------------------------------ writing
def write_capture_into(capture: Capture, folder: Path) -> None:
    """Write every view of ``capture`` into an existing (empty) folder, in the peer layout (and
    ``capture.json`` where its states' frames are separate)."""
    if capture.state_frames != "shared":
        (folder / CAPTURE_INFO).write_text(json.dumps({"state_frames": capture.state_frames}) + "\n")
    for state, splits in capture.views.items():
        for split, views in splits.items():
            if not views:
                continue
            cam0 = views[0].camera
            frames = []
            for v in views:
                rel = f"{state}/{split}/rgba/{v.name}.png"
                base = folder / state / split
                alpha8 = np.clip(np.round(v.alpha * 255.0), 0, 255).astype(np.uint8)
                rgb8 = np.clip(np.round(v.rgb * 255.0), 0, 255).astype(np.uint8)
                write_png(base / "rgba" / f"{v.name}.png", np.dstack([rgb8, alpha8]))
                depth_mm = np.clip(np.round(v.depth * 1000.0), 0, 65535).astype(np.uint16)
                write_png(base / "depth" / f"{v.name}.png", depth_mm)
                if v.labels is not None:
                    (base / "semantic").mkdir(parents=True, exist_ok=True)
                    np.save(base / "semantic" / f"{v.name}.npy", v.labels.astype(np.int32))
                frames.append({"file_path": rel, "time": STATE_TIME.get(state, 0.0),
                               "transform_matrix": opengl_from_opencv(v.camera.c2w).tolist()})
            meta = {
                "camera_angle_x": cam0.angle_x,
                "camera_angle_y": cam0.angle_y,
                "fl_x": float(cam0.K[0, 0]), "fl_y": float(cam0.K[1, 1]),
                "cx": float(cam0.K[0, 2]), "cy": float(cam0.K[1, 2]),
                "w": cam0.width, "h": cam0.height,
                "frames": frames,
            }
            (folder / transforms_name(split, state)).write_text(json.dumps(meta, indent=1) + "\n")


def save_capture(capture: Capture, out: str | Path, overwrite: bool = True) -> Path:
    """Write a capture folder atomically (nothing is left behind on failure)."""
    with atomic_directory(out, overwrite=overwrite) as tmp:
        write_capture_into(capture, tmp)
    return Path(out)
