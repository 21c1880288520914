"""The capture replayed through an export: render it at the capture's cameras and compare.

For each observed state the export is posed at that state and rendered offscreen from every camera
of the capture's test split (the training split where there is none), at the capture's resolution
and intrinsics, visual geometry only:

* an MJCF by MuJoCo: its own materials and textures under MuJoCo's default headlight;
* a URDF by PyBullet's TinyRenderer (no OpenGL needed): its visual meshes' textures and material
  colours, unlit (ambient 1, no diffuse or specular term): a URDF material says nothing of light,
  so the replay shows the colours the file gives.

Against the captured views:

* ``render_depth``: median |rendered - captured| depth (m) over pixels that both call object and
  where the capture has depth: where the visual surface sits relative to what the sensor saw.
* ``render_iou``: silhouette IoU, the rendered object against the capture's alpha mask, pooled over
  the views of the state.
* ``render_psnr``: colour PSNR (dB, RGB in [0, 1]) inside the capture's mask: how the twin looks
  against how the object looked. Where the render draws nothing it is black, as a capture's
  background is, whatever the renderer clears to.

Both cameras take a vertical field of view and a centred principal point, as every capture
``twin`` reads has (``twin.camera``); square pixels are assumed (fx = fy, checked). TinyRenderer
samples pixel corners, not centres: its projection is shifted by half a pixel to match.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAX_VIEWS = 8  # per state: enough views to average over, few enough for a validation step


@dataclass
class Replayed:
    """One state's renders against the capture. Figures as in the module docstring."""

    state: str
    views: int
    depth_median: float
    iou: float
    psnr: float
    renderer: str = "mujoco"


def _fovy_deg(i: int, c) -> float:
    """Vertical field of view (degrees) of camera ``c``; square pixels only."""
    fx, fy = float(c.K[0, 0]), float(c.K[1, 1])
    if abs(fx - fy) > 1e-3 * fy:
        raise ValueError(f"camera {i}: fx {fx:g} != fy {fy:g} (the replay renders square pixels)")
    return math.degrees(2 * math.atan(c.height / 2 / fy))


def _cameras_added(mjcf: Path, cams) -> "object":
    import mujoco

    from twin.camera import opengl_from_opencv
    from twin.geometry import quat_from_matrix
    from twin.stdio import no_mujoco_log

    no_mujoco_log()
    spec = mujoco.MjSpec.from_file(str(mjcf))
    for i, c in enumerate(cams):
        gl = opengl_from_opencv(c.c2w)  # MuJoCo cameras look down -Z with +Y up, as OpenGL's
        spec.worldbody.add_camera(name=f"twin_replay_{i}", pos=gl[:3, 3], quat=quat_from_matrix(gl[:3, :3]),
                                  fovy=_fovy_deg(i, c))
    return spec.compile()


def render_state_mujoco(mjcf: Path, config: dict[str, float], cams) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The MJCF at joint values ``config`` rendered at each camera of ``cams`` (one image size).

    Returns, per camera: rgb [H, W, 3] in [0, 1], depth [H, W] (m, along the optical axis, as a
    capture's), silhouette [H, W] bool (a visual geom drawn there).
    """
    import mujoco

    model = _cameras_added(mjcf, cams)
    data = mujoco.MjData(model)
    for name, q in config.items():
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid >= 0:
            data.qpos[model.jnt_qposadr[jid]] = q
    mujoco.mj_forward(model, data)
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 0
    opt.geomgroup[2] = 1  # visual geoms only
    renderer = mujoco.Renderer(model, cams[0].height, cams[0].width)
    out = []
    try:
        for i in range(len(cams)):
            cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, f"twin_replay_{i}")
            renderer.update_scene(data, cid, opt)
            rgb = renderer.render().astype(np.float64) / 255.0
            renderer.enable_depth_rendering()
            renderer.update_scene(data, cid, opt)
            depth = renderer.render().astype(np.float64)
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            renderer.update_scene(data, cid, opt)
            seg = renderer.render()[..., 0]
            renderer.disable_segmentation_rendering()
            out.append((rgb, depth, seg >= 0))
    finally:
        renderer.close()
    return out


def render_state_pybullet(urdf: Path, config: dict[str, float], cams,
                          near: float = 0.05, far: float = 20.0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The URDF at joint values ``config`` rendered by PyBullet's TinyRenderer at each camera of
    ``cams``; returns as :func:`render_state_mujoco`. ``near``/``far``: clip planes (m)."""
    from twin.camera import opengl_from_opencv
    from twin.stdio import captured_fd

    with captured_fd(1), captured_fd(2):  # the C library prints its build date and importer warnings
        import pybullet as p

        cid = p.connect(p.DIRECT)
        try:
            body = p.loadURDF(str(urdf), useFixedBase=True, physicsClientId=cid)
            for k in range(p.getNumJoints(body, physicsClientId=cid)):
                name = p.getJointInfo(body, k, physicsClientId=cid)[1].decode()
                if name in config:
                    p.resetJointState(body, k, float(config[name]), physicsClientId=cid)
            out = []
            for i, c in enumerate(cams):
                W, H = c.width, c.height
                proj = list(p.computeProjectionMatrixFOV(_fovy_deg(i, c), W / H, near, far))
                proj[8] += 1.0 / W  # half a pixel right and up: TinyRenderer samples pixel corners
                proj[9] += 1.0 / H
                view = np.linalg.inv(opengl_from_opencv(c.c2w)).T.ravel().tolist()  # column-major
                _, _, rgba, zbuf, seg = p.getCameraImage(W, H, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0,
                                                         lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0,
                                                         lightSpecularCoeff=0.0, physicsClientId=cid)
                rgb = np.asarray(rgba, np.uint8).reshape(H, W, 4)[..., :3].astype(np.float64) / 255.0
                zbuf = np.asarray(zbuf, np.float64).reshape(H, W)
                depth = far * near / (far - (far - near) * zbuf)  # OpenGL depth buffer to metres
                out.append((rgb, depth, np.asarray(seg).reshape(H, W) >= 0))
        finally:
            p.disconnect(physicsClientId=cid)
    return out


RENDERERS = {".xml": ("mujoco", render_state_mujoco), ".urdf": ("pybullet", render_state_pybullet)}


def compare(views, renders) -> tuple[float, float, float]:
    """(depth median m, IoU, PSNR dB) of renders against captured views (``twin.capture.View``).
    Where a render draws nothing it counts as black, the capture's background, whatever the renderer
    clears to (TinyRenderer: white)."""
    errs, inter, union, se, n = [], 0, 0, 0.0, 0
    for v, (rgb, depth, sil) in zip(views, renders):
        rgb = np.where(sil[..., None], rgb, 0.0)
        mask = v.mask
        inter += int((mask & sil).sum())
        union += int((mask | sil).sum())
        ok = mask & sil & (v.depth > 0)
        errs.append(np.abs(depth[ok] - v.depth[ok]))
        se += float(((rgb[mask] - np.asarray(v.rgb, np.float64)[mask]) ** 2).sum())
        n += int(mask.sum()) * 3
    e = np.concatenate(errs) if errs else np.zeros(0)
    depth_median = float(np.median(e)) if len(e) else math.inf
    iou = inter / union if union else 0.0
    psnr = 10 * math.log10(1.0 / max(se / n, 1e-12)) if n else 0.0
    return depth_median, iou, psnr


def as_capture(capture) -> "object":
    """``capture``: a ``twin.capture.Capture`` as it is, or its folder read (colour, depth, masks; no labels).
    A capture of two recordings in separate frames is refused: a twin lives in the start recording's frame."""
    from twin.capture import CAPTURE_INFO, Capture, load_capture
    from twin.errors import CaptureError

    cap = capture if isinstance(capture, Capture) else load_capture(capture, labels=False)
    if cap.state_frames != "shared":
        raise CaptureError((cap.root / CAPTURE_INFO) if cap.root else None,
                           "the states are two recordings in separate frames; compare against the registered capture "
                           "`twin reconstruct --corrected-capture DIR` writes", "state_frames")
    return cap


def replay(asset: str | Path, capture, states: dict[str, dict[str, float]],
           max_views: int = MAX_VIEWS) -> list[Replayed]:
    """Render ``asset`` (an MJCF .xml or a URDF) at the cameras of ``capture`` (a loaded capture or
    its folder) in each state of ``states`` and compare (module docstring)."""
    asset = Path(asset)
    if asset.suffix.lower() not in RENDERERS:
        raise ValueError(f"{asset}: the replay renders MJCF (.xml) or URDF (.urdf), not {asset.suffix!r}")
    renderer, render_state = RENDERERS[asset.suffix.lower()]

    cap = as_capture(capture)
    out = []
    for state, config in states.items():
        views = (cap.test(state) or cap.train(state))[:max_views] if state in cap.views else []
        if not views:
            continue
        renders = render_state(asset, config, [v.camera for v in views])
        out.append(Replayed(state, len(views), *compare(views, renders), renderer=renderer))
    return out
