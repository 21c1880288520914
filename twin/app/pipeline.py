"""The one pipeline: capture -> part labels -> reconstruction -> export -> validation.

The CLI, ``twin demo``, ``twin bench``, the benchmarks and the Python API (``import twin``) all call
these functions, so they share defaults (labels ``"auto"``, profile ``"cpu"``) and errors (a
:class:`twin.errors.TwinError` naming the file or option; the CLI prints it and exits 2).

Units: metres, radians, kilograms, seconds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from export.scene import Scene
from twin.atomic import check_not_input, check_replaceable
from twin.capture import Capture
from twin.errors import InputError
from twin.model import Twin

__all__ = ["Scene", "default_export_dir", "export", "find_labels", "load", "load_capture", "reconstruct", "prepare_capture",
           "recon_config", "run_reconstruction", "validate"]

BUNDLED_CAPTURE = Path(__file__).resolve().parents[2] / "assets" / "demo_capture"
DEFAULT_LABELS = "auto"
DEFAULT_PROFILE = "cpu"
DEVICES = ("cpu", "cuda")


@dataclass
class Reconstructed:
    """What one reconstruction gives: the twin, the part labels it used, the training log (the
    ``train_log.json`` written beside the twin) and the wall time in seconds."""

    twin: Twin
    labels: object  # recon.parts.PartLabels
    log: dict
    seconds: float


def check_out(out: str | Path, *inputs: str | Path | None) -> Path:
    """Refuse, before any slow work, an output folder twin may not replace (see :mod:`twin.atomic`) or
    one that holds an input."""
    out = Path(out)
    check_not_input(out, *[Path(p) for p in inputs if p is not None])
    check_replaceable(out)
    return out


# ------------------------------------------------------------------------------------------ capture
def load_capture(path: str | Path | None = None, splits: tuple[str, ...] = ("train",)) -> Capture:
    """Read a capture folder (default: the bundled ``assets/demo_capture``). Reconstruction reads the
    training views only; ``gt/`` is never read."""
    from twin.capture import load_capture as read

    return read(Path(path) if path is not None else BUNDLED_CAPTURE, splits=splits)


def prepare_capture(capture: Capture, config=None, seed: int = 0, part_ids: bool = False) -> Capture:
    """The capture as the reconstruction reads it: mixed depth pixels at depth edges dropped
    (:func:`recon.data.without_flying_pixels`, ``flying_rel``); noisy depth smoothed
    (:func:`recon.data.without_depth_noise`, ``denoise_ratio``); a capture from two recordings in
    unrelated frames (``state_frames == "separate"``) with its end recording moved into the start
    one's frame (:func:`recon.recordings.registered_capture`; with ``part_ids``, the capture's labels
    are taken as they are, ``--labels capture``, and the recordings registered on its largest part);
    then, where the config asks, every
    view's pose registered to the other views' depth (:func:`recon.poses.register_capture`). What was
    done is kept in ``capture.meta["pose_registration"]`` and its events (the reconstruction writes
    them to ``train_log.json``)."""
    from recon.data import without_depth_noise, without_flying_pixels
    from recon.poses import json_ready, register_capture
    from recon.recordings import registered_capture

    cfg = config or recon_config()
    cap, dropped = without_flying_pixels(capture, cfg.flying_rel)
    cap, denoised = without_depth_noise(cap, cfg.denoise_ratio, cfg.denoise_edge)
    cap, found = registered_capture(cap, cfg, seed, part_ids)
    cap, report = register_capture(cap, cfg, seed)
    summary, events = report.summary(), report.events()
    if found:
        summary["between_recordings"] = json_ready(found)
        events.insert(0, f"end recording registered to the start recording: {found['rotation_deg']:.1f} deg / "
                         f"{found['translation_mm']:.0f} mm, {100 * found['overlap']:.0f} % of its surface on the start's, "
                         f"{100 * found['agreeing_overlap']:.0f} % agreeing in colour "
                         f"(best other fit {100 * found['runner_up']:.0f} %)")
    if denoised:
        summary["depth_denoised"] = denoised
        events.insert(0, f"noisy depth smoothed in {denoised['smoothed']} of {denoised['views']} views: noise "
                         f"{denoised['noise_mm'][0]:.1f}-{denoised['noise_mm'][1]:.1f} mm, bilateral filter of "
                         f"{denoised['width_px'][0]:.1f}-{denoised['width_px'][1]:.1f} px")
    if dropped:
        events.insert(0, f"{dropped} mixed depth pixels at depth edges dropped (flying pixels)")
    cap.meta = {**cap.meta, "pose_registration": summary, "pose_registration_events": events}
    return cap


def write_corrected_capture(capture: Capture, log: dict, out: str | Path) -> Path:
    """Write ``capture``'s training views with the camera poses a reconstruction ended with (its
    ``train_log.json`` ``pose_refinement``: registration and refinement together; without refinement
    the registered poses ``capture`` holds) into ``out`` (replaced whole, atomically), in the capture
    layout, both states in one frame; other splits are not written."""
    from recon.poses import corrected
    from twin.atomic import atomic_directory
    from twin.capture import write_capture_into

    refined = log.get("pose_refinement") or {}
    views = {}
    for state, splits in capture.views.items():
        train = splits.get("train", [])
        poses = refined.get(state, {}).get("camera_to_world") if refined else [v.camera.c2w for v in train]
        if poses is None or len(poses) != len(train):
            raise InputError(None, f"the reconstruction logged no refined poses for the {state} state's "
                             f"{len(train)} training views", "pose_refinement")
        views[state] = {"train": [corrected(v, np.asarray(P) @ np.linalg.inv(v.camera.c2w))
                                  for v, P in zip(train, poses)]}
    out = Path(out)
    with atomic_directory(out) as tmp:
        write_capture_into(Capture(views=views, meta=capture.meta), tmp)
    return out


def find_labels(capture: Capture, labels: str = DEFAULT_LABELS, masks: str | Path | None = None, config=None):
    """The part labels (:class:`recon.parts.PartLabels`): ``labels`` is auto, capture, consistency
    or motion; ``masks`` a folder of the user's own per-view part masks; ``config`` a
    :class:`recon.parts.PartsConfig` (every threshold of the three ways; the defaults if None)."""
    from recon.parts import part_labels_for

    check_labels(labels, masks)
    return part_labels_for(capture, labels, None if masks is None else Path(masks), config)


def read_parts_options(path: str | Path | None = None):
    """:class:`recon.parts.PartsConfig` from a JSON file of part-label thresholds (the defaults if None)."""
    from recon.parts.config import PartsConfig, read_parts_config

    return PartsConfig() if path is None else read_parts_config(path)


def check_labels(labels: str, masks: str | Path | None = None) -> None:
    """Refuse an unknown label mode or a missing masks folder (before any slow work)."""
    from recon.parts import LABEL_MODES

    if labels not in LABEL_MODES:
        raise InputError(None, f"got {labels!r}; expected one of {', '.join(LABEL_MODES)}", "--labels")
    if masks is not None and not Path(masks).is_dir():
        raise InputError(masks, "no such folder of part masks", "--masks")


def recon_config(profile: str = DEFAULT_PROFILE, **overrides):
    """:class:`recon.config.ReconConfig` for a named profile (cpu, paper, tiny) with field overrides."""
    from recon.config import ReconConfig

    try:
        return ReconConfig.named(profile, **overrides)
    except ValueError as exc:
        raise InputError(None, str(exc), "--profile") from None


def check_device(device: str) -> None:
    if device not in DEVICES:
        raise InputError(None, f"got {device!r}; expected cpu or cuda", "--device")
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise InputError(None, "CUDA is not available on this machine; use --device cpu", "--device")


def check_pose_noise(deg: float, mm: float, frame: str = "auto") -> None:
    """The stated camera pose error (std, deg and mm) must be a number >= 0, and the frame the
    registered views keep one of recon.poses.FRAMES."""
    from recon.poses import FRAMES

    for name, val in (("--pose-noise-deg", deg), ("--pose-noise-mm", mm)):
        if not val >= 0:
            raise InputError(None, f"got {val}; expected a std >= 0", name)
    if frame not in FRAMES:
        raise InputError(None, f"got {frame!r}; expected one of {', '.join(FRAMES)}", "--pose-frame")


def run_reconstruction(capture: Capture, labels, config=None, device: str = "cpu", seed: int = 0,
                       progress: Callable[[int, int, str, float], None] | None = None,
                       out: str | Path | None = None) -> Reconstructed:
    """Reconstruct with given part labels; write the twin folder to ``out`` when given.

    ``progress(step, total, stage, loss)`` is called during training.
    """
    from recon.pipeline import reconstruct as train, save_reconstruction

    check_device(device)
    t0 = time.perf_counter()
    rec = train(capture, labels, config or recon_config(), device=device, seed=seed, progress=progress,
                name=Path(capture.root).resolve().name)
    if out is not None:
        save_reconstruction(rec, out)
    return Reconstructed(rec.twin, labels, rec.log, time.perf_counter() - t0)


def reconstruct(capture: Capture | str | Path | None = None, labels: str = DEFAULT_LABELS, *,
                masks: str | Path | None = None, config=None, profile: str = DEFAULT_PROFILE,
                device: str = "cpu", seed: int = 0, out: str | Path | None = None,
                progress: Callable[[int, int, str, float], None] | None = None, parts_config=None) -> Twin:
    """A twin from a two-state capture (a :class:`twin.capture.Capture` or its folder; default the
    bundled demo capture), as ``twin reconstruct`` makes it.

    Args:
        labels: where part labels come from (auto, capture, consistency, motion), as ``--labels``.
        masks: a folder of your own per-view part masks, as ``--masks``.
        config: a :class:`recon.config.ReconConfig`; default: the named ``profile``.
        out: also write the twin folder here (replaced whole), as ``--out``.
        parts_config: a :class:`recon.parts.PartsConfig` (the part-label thresholds), as ``--parts-options``.
    """
    check_device(device)
    check_labels(labels, masks)
    cfg = config or recon_config(profile)
    source = None if isinstance(capture, Capture) else Path(capture) if capture is not None else BUNDLED_CAPTURE
    if out is not None:
        check_out(out, source, masks)
    cap = prepare_capture(capture if isinstance(capture, Capture) else load_capture(source), cfg, seed,
                          part_ids=labels == "capture" and masks is None)
    return run_reconstruction(cap, find_labels(cap, labels, masks, parts_config), cfg, device, seed, progress,
                              out).twin


# ------------------------------------------------------------------------------------------ export
def load(path: str | Path, scale: float | None = None) -> Twin:
    """A twin folder (``twin.json``) or a URDF file (lengths times ``scale``, to metres)."""
    path = Path(path)
    if path.suffix.lower() == ".urdf":
        from twin.urdf_import import load_urdf

        return load_urdf(path, 1.0 if scale is None else scale)
    if scale is not None:
        raise InputError(None, "applies to a .urdf source only (a twin is in metres already)", "--scale")
    return Twin.load(path)


def default_export_dir(source: str | Path) -> Path:
    """Where ``twin export SOURCE`` writes by default: ``SOURCE/export``, or ``NAME_export`` beside a URDF."""
    source = Path(source)
    return (source.parent / f"{source.stem}_export") if source.suffix.lower() == ".urdf" else source / "export"


def formats_from(spec: str | Iterable[str]) -> list[str]:
    """``"all"``, ``"urdf,mjcf"`` or a list of format names -> the list of formats."""
    from export import FORMATS

    if isinstance(spec, str):
        return list(FORMATS) if spec == "all" else [f.strip() for f in spec.split(",") if f.strip()]
    return list(spec)


def export(twin: Twin | str | Path, out: str | Path | None = None, formats: str | Iterable[str] = "all",
           options=None, progress: Callable | None = None, scale: float | None = None):
    """Write URDF, MJCF and USD (``formats``) for a twin (object, folder or .urdf) into ``out``
    (default: as ``twin export``); returns :class:`export.ExportResult` (``.files``, ``.summary()``).

    ``options``: :class:`export.options.ExportOptions`; ``progress(part_name, decomposition)`` per part.
    """
    from export import export_twin

    source = None if isinstance(twin, Twin) else Path(twin)
    if source is not None and not source.exists():
        raise InputError(source, "no such twin folder or URDF (run `twin reconstruct` first, or give a path)")
    if out is None:
        if source is None and twin.root_dir is None:
            raise InputError(None, "a twin made in memory has no folder to export beside; give out=", "out")
        out = default_export_dir(source if source is not None else twin.root_dir)
    check_out(out, source)
    loaded = twin if source is None else (load(source, scale) if scale is not None else source)
    return export_twin(loaded, Path(out), formats_from(formats), options, progress)


# ------------------------------------------------------------------------------------------ validate
def validate(path: str | Path, twin: Twin | str | Path | None = None, capture: str | Path | None = None,
             seed: int = 0, thresholds=None):
    """Load every export (or scene) at ``path`` in the simulators and check it, as ``twin validate``;
    returns :class:`sim_tests.Report` (``.ok``, ``.failures``, ``.table()``). ``thresholds``:
    :class:`sim_tests.checks.Thresholds` (default: the documented ones)."""
    from sim_tests import validate as run

    return run(path, twin=twin, capture=capture, seed=seed, thresholds=thresholds)
