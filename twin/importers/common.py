"""What every recording reader shares: options, checked file access, and one frame to a capture view.

A reader turns its format's frame into colour (BGR uint8), depth (metres, 0 = none), an optional
mask and confidence, pinhole intrinsics at the colour image's size and an OpenGL camera-to-world;
:func:`frame_view` does the rest the same way for every format: depth smaller than the colour image
sets the view's size, confidence and range filter the depth, ``bbox`` crops to the object, and
without a mask the object is the depth that is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from twin.atomic import confined
from twin.camera import Camera, opencv_from_opengl
from twin.capture import STATES, Capture, View, save_capture
from twin.errors import CaptureError, is_number

CONFIDENCE_LEVELS = ("low", "medium", "high")


@dataclass
class ImportOptions:
    """How a recording becomes capture views.

    Attributes:
        depth_scale: metres per depth PNG unit; ``None``: the format's own (nerfstudio's
            ``depth_unit_scale_factor``, else 0.001).
        bbox: (2,3) world box (metres, min and max corner): only depth inside it is the object.
        max_depth: depth beyond this (m) is dropped (sensors' far range is their noisiest).
        test_every: every n-th frame goes to the test split (0: all train).
        min_confidence: where a recording has per-pixel depth confidence (Record3D, Polycam), depth
            below this level (``low`` < ``medium`` < ``high``) is dropped.
        crop: ``auto``: a recording without masks (and without ``bbox``) is cropped to the object
            standing on its support plane (:mod:`twin.importers.crop`); ``none``: all its depth is the object.
        state_frames: ``separate`` (two recordings, unrelated frames: `twin reconstruct` registers them),
            ``shared`` (one frame already), or ``None``: the format's own (phone apps: separate).
    """

    depth_scale: float | None = None
    bbox: np.ndarray | None = None
    max_depth: float | None = None
    test_every: int = 0
    min_confidence: str = "medium"
    crop: str = "auto"
    state_frames: str | None = None


def number(file: Path, where: str, v: Any, positive: bool = False) -> float:
    """``v`` as a finite float (positive if asked), else a :class:`CaptureError` naming ``file`` and ``where``."""
    if not is_number(v) or not math.isfinite(v) or (positive and v <= 0):
        raise CaptureError(file, f"expected a {'positive ' if positive else ''}number, got {v!r}", where)
    return float(v)


def read_image(listed_in: Path, path: Path, where: str, flags: int) -> np.ndarray:
    """An image file named by ``listed_in`` (field ``where``), read with OpenCV ``flags``."""
    import cv2

    if not path.is_file():
        raise CaptureError(path, f"listed in {listed_in.name} ({where}) but does not exist")
    img = cv2.imread(str(path), flags)
    if img is None:
        raise CaptureError(path, "cannot be read as an image (PNG or JPEG expected)")
    return img


def inside(root: Path, listed_in: Path, where: str, rel: Any) -> Path:
    """The file ``rel`` relative to the recording folder ``root``; refused when absolute or leading outside."""
    if not isinstance(rel, str) or not rel:
        raise CaptureError(listed_in, "expected a relative file path", where)
    if Path(rel).is_absolute():
        raise CaptureError(listed_in, f"{rel!r} is absolute; expected a path relative to the recording folder", where)
    full = confined(root, Path(rel))
    if full is None:
        raise CaptureError(listed_in, f"{rel!r} leads outside the recording folder", where)
    return full


def rotation_checked(file: Path, where: str, M: Any) -> np.ndarray:
    """``M`` as a 4x4 rigid camera-to-world (no scale, shear or mirror), else a :class:`CaptureError`."""
    try:
        M = np.asarray(M, dtype=np.float64)
    except (TypeError, ValueError):
        M = np.zeros(0)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise CaptureError(file, "expected a 4x4 matrix of numbers", where)
    R = M[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
        raise CaptureError(file, "the rotation part is not a rotation (no scale, shear or mirror: scaled or "
                                 "re-centred poses cannot be used, metres are needed)", where)
    return M


def confidence_keep(conf: np.ndarray, levels: tuple[int, int, int], opts: ImportOptions) -> np.ndarray:
    """Pixels whose confidence ``conf`` (the format's values for low, medium, high: ``levels``) reaches ``opts.min_confidence``."""
    if opts.min_confidence not in CONFIDENCE_LEVELS:
        raise ValueError(f"min_confidence must be one of {CONFIDENCE_LEVELS}, not {opts.min_confidence!r}")
    return conf >= levels[CONFIDENCE_LEVELS.index(opts.min_confidence)]


def frame_view(name: str, state: str, split: str, bgr: np.ndarray, depth: np.ndarray, K: np.ndarray,
               c2w_gl: np.ndarray, opts: ImportOptions, file: Path, where: str, mask: np.ndarray | None = None,
               keep: np.ndarray | None = None) -> View:
    """One recorded frame as a capture view (see the module docstring).

    Args:
        bgr: [H, W, 3] uint8 colour. depth: [h, w] metres, 0 = none (h x w may be smaller, same aspect).
        K: [3, 3] pinhole intrinsics at the colour image's size (pixel-centre convention).
        c2w_gl: [4, 4] camera-to-world, OpenGL convention (camera looks down -Z, +Y up), metres.
        file, where: the file and field named in an error.
        mask: optional [H, W] object mask (> 0 = object). keep: optional [h, w] bool, depth to keep
            (e.g. confidence); dropped depth is no measurement.
    """
    import cv2

    H, W = bgr.shape[:2]
    if mask is not None and mask.shape != (H, W):
        raise CaptureError(file, f"mask is {mask.shape[1]}x{mask.shape[0]}, the image {W}x{H}", where)
    dh, dw = depth.shape
    if keep is not None and keep.shape != depth.shape:
        raise CaptureError(file, f"confidence is {keep.shape[1]}x{keep.shape[0]}, the depth {dw}x{dh}", where)
    if (dh, dw) != (H, W):
        if abs(dw / W - dh / H) > 0.01:
            raise CaptureError(file, f"depth {dw}x{dh} has another aspect ratio than the image {W}x{H}", where)
        S = np.diag([dw / W, dh / H, 1.0])
        K = S @ K
        bgr = cv2.resize(bgr, (dw, dh), interpolation=cv2.INTER_AREA)
        if mask is not None:
            mask = cv2.resize(mask, (dw, dh), interpolation=cv2.INTER_NEAREST)
        H, W = dh, dw
    cam = Camera(K=np.asarray(K, np.float64), c2w=opencv_from_opengl(c2w_gl), width=W, height=H)
    depth = depth.astype(np.float32)
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    if keep is not None:
        depth[~keep] = 0.0
    ok = depth > 0
    if opts.max_depth is not None:
        ok &= depth <= opts.max_depth
    if opts.bbox is not None:
        pts, pix = cam.backproject(depth, ok)
        box = np.all((pts >= opts.bbox[0]) & (pts <= opts.bbox[1]), axis=1)
        ok = np.zeros_like(ok)
        ok[pix[box, 0], pix[box, 1]] = True
    alpha = (mask > 0) if mask is not None else ok.copy()
    if opts.bbox is not None or opts.max_depth is not None:
        alpha &= ok | (depth <= 0)  # a masked pixel without depth stays; one outside the box goes
    depth[~ok | ~alpha] = 0.0
    rgb = bgr[..., ::-1].astype(np.float32) / 255.0
    return View(name=name, state=state, split=split, camera=cam, rgb=np.ascontiguousarray(rgb),
                alpha=alpha.astype(np.float32), depth=depth)


def split_of(i: int, opts: ImportOptions) -> str:
    """Frame ``i``'s split: every ``test_every``-th frame is a test view."""
    return "test" if opts.test_every and (i % opts.test_every == opts.test_every - 1) else "train"


def checked_views(file: Path, out: dict[str, list[View]]) -> dict[str, list[View]]:
    """Refuse a recording without training views or without the object in any of them."""
    if not out["train"]:
        raise CaptureError(file, "no training frame (every frame went to the test split)", "frames")
    if not any(((v.alpha >= 0.5) & (v.depth > 0)).any() for v in out["train"]):
        raise CaptureError(file, "no frame shows the object: no depth inside the masks (or the --bbox / "
                                 "--max-depth / confidence)")
    return out


def import_recordings(read: Callable[[Path, str, ImportOptions], dict[str, list[View]]], fmt: str,
                      start: str | Path, end: str | Path, out: str | Path,
                      options: ImportOptions | None = None, frames: str = "separate",
                      masked: Callable[[Path], bool] = lambda folder: False) -> Capture:
    """Read the start and end recordings with ``read(folder, state, options)``, crop those without masks
    (``masked(folder)`` false) to the object, and write them as a twin capture folder ``out``
    (atomically). ``frames``: the format's ``state_frames`` where the options give none."""
    from twin.importers.crop import crop_views

    opts = options or ImportOptions()
    views, crops = {}, {}
    for state, folder in zip(STATES, (start, end)):
        views[state] = read(Path(folder), state, opts)
        if opts.crop == "auto" and opts.bbox is None and not masked(Path(folder)):
            both, report = crop_views(views[state]["train"] + views[state]["test"], file=Path(folder))
            n = len(views[state]["train"])
            views[state] = checked_views(Path(folder), {"train": both[:n], "test": both[n:]})
            crops[state] = report.summary()
    meta = {"imported_from": {"format": fmt, "start": str(start), "end": str(end)}, "crop": crops}
    capture = Capture(views=views, meta=meta, state_frames=opts.state_frames or frames)
    save_capture(capture, out)
    capture.root = Path(out)
    return capture
