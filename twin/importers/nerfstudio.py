"""nerfstudio recordings in, and out: one ``transforms.json`` folder per state <-> a twin capture.

The layout (docs.nerf.studio, "Data conventions"), which phone and RGB-D capture apps export and
``ns-process-data`` writes::

    RECORDING/
      transforms.json      intrinsics at the top (shared) or in each frame, and ``frames``
      images/...           8-bit RGB(A) PNG or JPEG (``file_path``)
      depth/...            16-bit PNG, value x ``depth_unit_scale_factor`` = metres (default 0.001),
                           or .npy float metres (``depth_file_path``)
      masks/...            optional 8-bit PNG, > 127 = the object (``mask_path``)

* intrinsics: ``fl_x``, ``fl_y``, ``cx``, ``cy`` (pixels, pixel-centre convention as ours), ``w``,
  ``h``; ``camera_model`` ``OPENCV`` (``k1 k2 k3 p1 p2``) or ``OPENCV_FISHEYE`` (``k1..k4``):
  distorted images are undistorted to the same pinhole intrinsics (colour bilinear, depth and mask
  nearest). A frame's own values override the top-level ones.
* ``transform_matrix``: 4x4 camera-to-world, OpenGL convention (camera looks down -Z, +Y up), metres.
* depth smaller than the colour image (phone LiDAR: 256x192 beside 1920x1440) sets the capture's
  resolution: colour and mask are resized to it and the intrinsics scaled.

Without masks, the object is what lies inside ``bbox`` (world, metres) and nearer than
``max_depth`` (both also filter masked recordings), or else what the crop finds standing on the support
plane (:mod:`twin.importers.crop`). Two nerfstudio recordings are taken to share one world frame (one
COLMAP / SLAM run over both); ``ImportOptions.state_frames = "separate"`` (``--frames separate``) marks
them as unrelated, and the reconstruction registers them (:mod:`recon.recordings`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from twin.camera import opengl_from_opencv
from twin.capture import Capture, View
from twin.errors import CaptureError, read_json
from twin.imageio import write_png
from twin.importers.common import (ImportOptions, checked_views, frame_view, import_recordings as _import, inside,
                                   number, read_image, rotation_checked, split_of)

INTRINSICS = ("fl_x", "fl_y", "cx", "cy", "w", "h")
DISTORTION = {"OPENCV": ("k1", "k2", "p1", "p2", "k3"), "OPENCV_FISHEYE": ("k1", "k2", "k3", "k4")}
DEFAULT_DEPTH_SCALE = 0.001  # nerfstudio's default: 16-bit depth PNGs in millimetres


def _depth(root: Path, tf: Path, where: str, rel: Any, scale: float) -> np.ndarray:
    path = inside(root, tf, where, rel)
    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise CaptureError(path, f"listed in {tf.name} ({where}) but does not exist")
        try:
            d = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - numpy raises several types for corrupt files
            raise CaptureError(path, f"cannot read depth: {exc}") from None
        if d.ndim != 2 or not np.issubdtype(d.dtype, np.number):
            raise CaptureError(path, f"expected a 2-D array of depths, got {d.dtype} {d.shape}")
        d = d.astype(np.float64)
    else:
        import cv2

        d = read_image(tf, path, where, cv2.IMREAD_UNCHANGED)
        if d.ndim != 2 or d.dtype != np.uint16:
            raise CaptureError(path, f"expected a single-channel 16-bit depth PNG, got {d.dtype} {d.shape}")
        d = d.astype(np.float64)
    d = d * scale
    d[~np.isfinite(d) | (d < 0)] = 0.0
    return d


def _undistort(K: np.ndarray, model: str, coeffs: np.ndarray, size: tuple[int, int], images: list[tuple[np.ndarray, int]]):
    """Undistort (H,W[,C]) images to the pinhole ``K`` (interpolation per image: cv2 flag)."""
    import cv2

    if model == "OPENCV_FISHEYE":
        m1, m2 = cv2.fisheye.initUndistortRectifyMap(K, coeffs[:4], np.eye(3), K, size, cv2.CV_32FC1)
    else:
        k1, k2, p1, p2, k3 = coeffs
        m1, m2 = cv2.initUndistortRectifyMap(K, np.array([k1, k2, p1, p2, k3]), np.eye(3), K, size, cv2.CV_32FC1)
    return [cv2.remap(img, m1, m2, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0) for img, interp in images]


def _intrinsics(tf: Path, where: str, field) -> tuple[float, float, float, float, str, np.ndarray]:
    """``fl_x, fl_y, cx, cy`` (pixels), the camera model and its distortion coefficients of a frame;
    ``field(key, default)`` looks a key up in the frame, then at the top of the file."""
    missing = [k for k in ("fl_x", "fl_y", "cx", "cy") if field(k) is None]
    if missing:
        raise CaptureError(tf, f"no {', '.join(missing)} (neither in the frame nor at the top)", where)
    fx, fy, cx, cy = (number(tf, f"{where}.{k}", field(k), positive=k.startswith("fl")) for k in ("fl_x", "fl_y", "cx", "cy"))
    model = field("camera_model", "OPENCV")
    if model not in DISTORTION:
        raise CaptureError(tf, f"camera_model {model!r} is not supported; expected one of {sorted(DISTORTION)}",
                           f"{where}.camera_model")
    return fx, fy, cx, cy, model, np.array([number(tf, f"{where}.{k}", field(k, 0.0)) for k in DISTORTION[model]])


def _read_frame(root: Path, tf: Path, data: dict, i: int, scale: float, opts: ImportOptions, state: str,
                split: str) -> View:
    """Frame ``i`` of ``data`` (a parsed transforms.json) as a view (see the module docs)."""
    import cv2

    fr = data["frames"][i]
    where = f"frames[{i}]"
    if not isinstance(fr, dict):
        raise CaptureError(tf, "expected an object", where)

    def field(k, default=None):
        return fr.get(k, data.get(k, default))

    fx, fy, cx, cy, model, coeffs = _intrinsics(tf, where, field)
    M = rotation_checked(tf, f"{where}.transform_matrix", fr.get("transform_matrix"))
    bgr = read_image(tf, inside(root, tf, f"{where}.file_path", fr.get("file_path")), f"{where}.file_path",
                     cv2.IMREAD_COLOR)
    if "depth_file_path" not in fr:
        raise CaptureError(tf, "no depth_file_path: twin needs depth in every frame", where)
    depth = _depth(root, tf, f"{where}.depth_file_path", fr["depth_file_path"], scale)
    mask = None
    if fr.get("mask_path") is not None:
        m = read_image(tf, inside(root, tf, f"{where}.mask_path", fr["mask_path"]), f"{where}.mask_path",
                       cv2.IMREAD_GRAYSCALE)
        mask = (m > 127).astype(np.uint8)
    H, W = bgr.shape[:2]
    if (field("w", W), field("h", H)) != (W, H):
        raise CaptureError(tf, f"states {field('w')}x{field('h')} but the image is {W}x{H} (w x h)", where)
    if mask is not None and mask.shape != (H, W):
        raise CaptureError(tf, f"mask is {mask.shape[1]}x{mask.shape[0]}, the image {W}x{H}", f"{where}.mask_path")
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    if np.any(coeffs != 0):
        imgs = [(bgr, cv2.INTER_LINEAR)] + ([(mask, cv2.INTER_NEAREST)] if mask is not None else [])
        und = _undistort(K, model, coeffs, (W, H), imgs)
        bgr, mask = und[0], (und[1] if mask is not None else None)
        if depth.shape == (H, W):
            depth = _undistort(K, model, coeffs, (W, H), [(depth.astype(np.float32), cv2.INTER_NEAREST)])[0]
        else:
            raise CaptureError(tf, "distorted images need depth at the colour image's size", f"{where}.depth_file_path")
    return frame_view(f"{i:04d}", state, split, bgr, depth, K, M, opts, tf, f"{where}.depth_file_path", mask=mask)


def read_recording(folder: str | Path, state: str, options: ImportOptions | None = None) -> dict[str, list[View]]:
    """The views of one state's nerfstudio recording, per split (``train``, ``test``).

    Every problem raises :class:`CaptureError` naming the file and field.
    """
    opts = options or ImportOptions()
    root = Path(folder)
    tf = root / "transforms.json"
    if not tf.is_file():
        raise CaptureError(tf, "missing: a nerfstudio recording folder holds transforms.json")
    data = read_json(tf, CaptureError)
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list) or not data["frames"]:
        raise CaptureError(tf, "expected a JSON object with a non-empty list of frames", "frames")
    scale = opts.depth_scale if opts.depth_scale is not None else data.get("depth_unit_scale_factor", DEFAULT_DEPTH_SCALE)
    scale = number(tf, "depth_unit_scale_factor", scale, positive=True)
    out: dict[str, list[View]] = {"train": [], "test": []}
    for i, fr in enumerate(data["frames"]):
        split = split_of(i, opts)
        out[split].append(_read_frame(root, tf, data, i, scale, opts, state, split))
    return checked_views(tf, out)


def import_recordings(start: str | Path, end: str | Path, out: str | Path, options: ImportOptions | None = None) -> Capture:
    """Read the start and end recordings and write them as a twin capture folder ``out`` (atomically)."""
    return _import(read_recording, "nerfstudio", start, end, out, options, frames="shared", masked=has_masks)


def has_masks(folder: Path) -> bool:
    """Whether the recording's frames name object masks (``mask_path``): then it needs no crop."""
    try:
        data = json.loads((Path(folder) / "transforms.json").read_text())
    except (OSError, ValueError):
        return False
    frames = data.get("frames") if isinstance(data, dict) else None
    return isinstance(frames, list) and any(isinstance(f, dict) and f.get("mask_path") for f in frames)


def write_recording(views: list[View], folder: str | Path, depth_scale: float = DEFAULT_DEPTH_SCALE) -> Path:
    """Write views (one state) as a nerfstudio recording in an existing folder (for nerfstudio tools, and
    tests); every frame carries its own intrinsics. Returns the ``transforms.json``."""
    folder = Path(folder)
    frames = []
    for i, v in enumerate(views):
        name = f"frame_{i:05d}.png"
        rgb8 = np.clip(np.round(v.rgb * 255.0), 0, 255).astype(np.uint8)
        write_png(folder / "images" / name, rgb8)
        write_png(folder / "depth" / name, np.clip(np.round(v.depth / depth_scale), 0, 65535).astype(np.uint16))
        write_png(folder / "masks" / name, ((v.alpha >= 0.5) * 255).astype(np.uint8))
        K = v.camera.K
        frames.append({"file_path": f"images/{name}", "depth_file_path": f"depth/{name}", "mask_path": f"masks/{name}",
                       "fl_x": float(K[0, 0]), "fl_y": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
                       "w": v.camera.width, "h": v.camera.height,
                       "transform_matrix": opengl_from_opencv(v.camera.c2w).tolist()})
    tf = folder / "transforms.json"
    tf.write_text(json.dumps({"camera_model": "OPENCV", "depth_unit_scale_factor": depth_scale, "frames": frames},
                             indent=1) + "\n")
    return tf
