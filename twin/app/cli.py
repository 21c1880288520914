"""The ``twin`` command line.

Every command: ``--help``; exit 0 on success, 2 on unusable input with a one-line reason (no stack
trace for a user's mistake), 1 when a check fails (``twin validate``).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from twin.errors import Interrupted, TwinError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Simulation-ready digital twins of articulated objects from two-state RGB-D captures.")

DEFAULT_TWIN_DIR = Path("twin_out")


@app.callback()
def _root() -> None:
    """Simulation-ready digital twins of articulated objects from two-state RGB-D captures."""  # `twin reconstruct` writes here and `twin export` reads it by default


def _progress():
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    transient=True, disable=not sys.stderr.isatty())


def _status(text: str):
    """A spinner on stderr for a step without a count (part discovery takes seconds to minutes); a plain
    line when stderr is not a terminal."""
    from rich.console import Console

    console = Console(stderr=True)
    if console.is_terminal:
        return console.status(text)
    return _timed_line(text)


@contextlib.contextmanager
def _timed_line(text: str):
    """Off a terminal: one line once the step is done, with its time (an error in it stays the only line)."""
    t0 = time.perf_counter()
    yield
    _log_line(f"      {text}: done in {time.perf_counter() - t0:.0f} s")


def _log_line(text: str) -> None:
    """One progress line on stderr: what a log file or CI shows in place of the progress bar."""
    print(text, file=sys.stderr, flush=True)


def _stage_reporter(prog, task):
    """Training progress: the bar on a terminal; elsewhere one line per stage, with the elapsed time."""
    t0, seen = time.perf_counter(), []

    def on_step(i, n, stage, loss):
        prog.update(task, completed=i, total=n, description=f"{stage:8s} loss {loss:.4f}")
        if not sys.stderr.isatty() and (not seen or seen[-1] != stage):
            seen.append(stage)
            _log_line(f"      {stage} (step {i}/{n}, {time.perf_counter() - t0:.0f} s)")

    return on_step


def _part_reporter(prog, task):
    """Decomposition progress: the bar on a terminal; elsewhere one line per part, with the elapsed time."""
    t0, done = time.perf_counter(), []

    def on_part(name, d):
        done.append(name)
        prog.update(task, completed=len(done), description=f"decomposed {name} ({len(d.hulls)} pieces, {d.method})")
        if not sys.stderr.isatty():
            _log_line(f"      decomposed {name}: {len(d.hulls)} convex pieces ({d.method}, {time.perf_counter() - t0:.0f} s)")

    return on_part


def _emit(data: dict, as_json: bool, lines: list[str]) -> None:
    if as_json:
        print(json.dumps(data, indent=2))
    else:
        for ln in lines:
            print(ln)


# ----------------------------------------------------------------------------------------- synth
@app.command()
def synth(
    out: Optional[Path] = typer.Option(None, "--out", help="Folder to write the capture to (replaced whole)."),
    category: Optional[str] = typer.Option(None, "--category", help="Object category (see --list)."),
    urdf: Optional[Path] = typer.Option(None, "--urdf", help="Render this URDF instead of a procedural object."),
    parts: Optional[int] = typer.Option(None, "--parts", help="Number of parts, the static base included."),
    seed: int = typer.Option(0, "--seed", help="Seeds the object, cameras, states and noise."),
    masks: str = typer.Option("consistent", "--masks", help="Part labels: consistent, inconsistent or none."),
    views: Optional[int] = typer.Option(None, "--views", help="Training views per state [default: 32; paper 100]."),
    test_views: Optional[int] = typer.Option(None, "--test-views", help="Test views per state [default: 8; paper 20]."),
    resolution: Optional[int] = typer.Option(None, "--resolution", help="Image size in pixels [default: 128; paper 800]."),
    depth_noise: float = typer.Option(0.0, "--depth-noise", help="Depth noise std in mm (at 1 m; grows with depth^2)."),
    depth_holes: float = typer.Option(0.0, "--depth-holes", help="Fraction of object pixels without depth (blobs)."),
    flying_pixels: float = typer.Option(0.0, "--flying-pixels", help="Fraction of the object's depth-edge pixels mixed with what lies behind the edge."),
    depth_step: float = typer.Option(0.0, "--depth-step", help="Depth quantisation step in mm (at 1 m; grows with depth^2)."),
    exposure_change: float = typer.Option(0.0, "--exposure-change", help="Std of the end recording's exposure and white-balance gain against the start's (0.1 = about 10 %)."),
    pose_noise_deg: float = typer.Option(0.0, "--pose-noise-deg", help="Camera rotation error std written to the capture (deg)."),
    pose_noise_mm: float = typer.Option(0.0, "--pose-noise-mm", help="Camera position error std written to the capture (mm)."),
    pose_drift: bool = typer.Option(False, "--pose-drift", help="Write each state as a recording: its views in the order of a walk round the object, the pose error a random walk along it from an exact first view, reaching the stds at the last, as SLAM and odometry drift; otherwise the error is independent per view."),
    unregistered: bool = typer.Option(False, "--unregistered", help="Write the end state as a second recording in its own frame (its cameras moved by one random rigid transform), as two phone recordings are."),
    scene: bool = typer.Option(False, "--scene", help="The object stands on a floor with a box beside it (colour and depth show them; alpha stays the object's mask): input for the crop of `twin import`."),
    one_colour: bool = typer.Option(False, "--one-colour", help="Paint every part the first part's colour (no part-coded hue; textures stay)."),
    paper: bool = typer.Option(False, "--paper", help="The MPArt-90 protocol: 800x800, 100 train + 20 test views per state."),
    scale: float = typer.Option(1.0, "--scale", help="The URDF's lengths times this, to metres (dataset models are size-normalised)."),
    list_: bool = typer.Option(False, "--list", help="Print the category names, one per line, and exit."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Generate a two-state RGB-D capture of an articulated object, with exact ground truth (gt/)."""
    from twin.synth.objects import category_names, make_object, urdf_object
    from twin.synth.synthesize import SynthOptions, synthesize

    if list_:
        print("\n".join(category_names()))
        return
    if out is None:
        raise TwinError("--out DIR is required (where to write the capture)")
    if (category is None) == (urdf is None):
        raise TwinError("give exactly one of --category NAME or --urdf PATH")
    if masks not in ("consistent", "inconsistent", "none"):
        raise TwinError(f"--masks: got {masks!r}; expected consistent, inconsistent or none")
    base = SynthOptions.paper() if paper else SynthOptions()
    opts = SynthOptions(views=views or base.views, test_views=base.test_views if test_views is None else test_views,
                        resolution=resolution or base.resolution, masks=masks, depth_noise_mm=depth_noise,
                        depth_holes=depth_holes, flying_pixels=flying_pixels, depth_step_mm=depth_step, exposure_change=exposure_change,
                        pose_noise_deg=pose_noise_deg, pose_noise_mm=pose_noise_mm, pose_drift=pose_drift, unregistered=unregistered,
                        scene=scene, one_colour=one_colour, seed=seed)
    for name, val, lo in (("--views", opts.views, 1), ("--test-views", opts.test_views, 0), ("--resolution", opts.resolution, 16)):
        if val < lo:
            raise TwinError(f"{name}: got {val}; expected at least {lo}")
    if not 0 <= flying_pixels <= 1 or depth_step < 0 or exposure_change < 0:
        raise TwinError("--flying-pixels must be in [0, 1]; --depth-step and --exposure-change must be >= 0")
    if not 0 <= depth_holes < 1 or depth_noise < 0 or pose_noise_deg < 0 or pose_noise_mm < 0:
        raise TwinError("noise options must be >= 0 and --depth-holes below 1")
    t0 = time.perf_counter()
    if urdf is not None:
        twin = urdf_object(urdf, seed, scale)
        if parts is not None and parts != len(twin.parts):
            raise TwinError(f"--parts {parts}: the URDF {urdf} has {len(twin.parts)} parts")
        if not twin.movable_joints:
            raise TwinError(f"{urdf}: the URDF has no movable joint to articulate")
    else:
        if scale != 1.0:
            raise TwinError("--scale applies to --urdf models only")
        twin = make_object(category, parts, seed)
    from twin.app.pipeline import check_out

    check_out(out, urdf)
    with _progress() as prog:
        task = prog.add_task(f"rendering {twin.name}", total=2 * (opts.views + opts.test_views))
        synthesize(twin, out, opts, progress=lambda d, t: prog.update(task, completed=d))
    dt = time.perf_counter() - t0
    _emit({"out": str(out), "name": twin.name, "parts": len(twin.parts), "joints": len(twin.movable_joints),
           "views_per_state": opts.views, "test_views_per_state": opts.test_views, "resolution": opts.resolution,
           "masks": masks, "seconds": round(dt, 3)}, as_json,
          [f"wrote {out} ({twin.name}: {len(twin.parts)} parts, {opts.views}+{opts.test_views} views per state at "
           f"{opts.resolution}px, masks {masks}) in {dt:.1f} s", f"ground truth: {out}/gt/ (twin: {out}/gt/twin/)"])


# ----------------------------------------------------------------------------------------- import
@app.command("import")
def import_(
    start: Path = typer.Argument(..., help="The start state's recording (folder, or .r3d file)."),
    end: Path = typer.Argument(..., help="The end state's recording (its own frame or the start's: see --frames)."),
    out: Path = typer.Option(..., "--out", help="Capture folder to write (replaced whole)."),
    fmt: str = typer.Option("nerfstudio", "--from", help="Recording format: nerfstudio (transforms.json with depth), polycam (a raw-data export's folder) or record3d (an .r3d file). docs/importing.md"),
    depth_scale: Optional[float] = typer.Option(None, "--depth-scale", help="Metres per depth PNG unit [default: the file's depth_unit_scale_factor, else 0.001]."),
    bbox: Optional[str] = typer.Option(None, "--bbox", help="Only depth inside this world box is the object: xmin,ymin,zmin,xmax,ymax,zmax (m)."),
    max_depth: Optional[float] = typer.Option(None, "--max-depth", help="Drop depth beyond this (m)."),
    test_every: int = typer.Option(0, "--test-every", help="Every n-th frame goes to the test split (0: none)."),
    min_confidence: str = typer.Option("medium", "--min-confidence", help="Drop depth below this confidence where the recording has it: low, medium or high."),
    crop: str = typer.Option("auto", "--crop", help="auto: a recording without masks (and no --bbox) is cropped to the object on its support plane; none: all its depth is the object."),
    frames: Optional[str] = typer.Option(None, "--frames", help="separate (two recordings, unrelated frames: reconstruct registers them) or shared [default: separate for polycam and record3d, shared for nerfstudio]."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Turn two recordings (one per state) into a capture `twin reconstruct` reads."""
    from twin.app.pipeline import check_out
    from twin.importers import FORMATS, import_recordings
    from twin.importers.common import CONFIDENCE_LEVELS, ImportOptions

    if fmt not in FORMATS:
        raise TwinError(f"--from {fmt!r}: the formats read are: {', '.join(FORMATS)}")
    if min_confidence not in CONFIDENCE_LEVELS:
        raise TwinError(f"--min-confidence {min_confidence!r}: expected one of {', '.join(CONFIDENCE_LEVELS)}")
    if crop not in ("auto", "none"):
        raise TwinError(f"--crop {crop!r}: expected auto or none")
    if frames not in (None, "shared", "separate"):
        raise TwinError(f"--frames {frames!r}: expected shared or separate")
    box = None
    if bbox is not None:
        try:
            vals = [float(v) for v in bbox.split(",")]
        except ValueError:
            vals = []
        if len(vals) != 6 or not all(np.isfinite(vals)) or any(vals[i] >= vals[i + 3] for i in range(3)):
            raise TwinError(f"--bbox {bbox!r}: expected xmin,ymin,zmin,xmax,ymax,zmax in metres, each min below its max")
        box = np.array([vals[:3], vals[3:]])
    for name, v in (("--depth-scale", depth_scale), ("--max-depth", max_depth)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise TwinError(f"{name} must be a positive number, got {v}")
    if test_every < 0:
        raise TwinError("--test-every must be >= 0")
    check_out(out, start, end)
    t0 = time.perf_counter()
    with _status(f"reading the {fmt} recordings"):
        cap = import_recordings(fmt, start, end, out, ImportOptions(depth_scale, box, max_depth, test_every, min_confidence,
                                                                   crop, frames))
    n = {s: {k: len(v) for k, v in cap.views[s].items()} for s in cap.views}
    res = cap.train("start")[0].camera
    crops = cap.meta.get("crop", {})
    _emit({"out": str(out), "format": fmt, "views": n, "resolution": [res.width, res.height],
           "state_frames": cap.state_frames, "crop": crops, "seconds": round(time.perf_counter() - t0, 2)}, as_json,
          [f"wrote {out}: " + ", ".join(f"{s} {v['train']} train + {v['test']} test views" for s, v in n.items())
           + f" at {res.width}x{res.height} from {fmt} recordings"
           + ("; the states are separate recordings (reconstruct registers them)" if cap.state_frames == "separate" else "")]
          + [f"  {s}: cropped to the object on its support plane, {100 * c['kept_depth_share']:.0f} % of the depth kept"
             if c["support_plane"] else f"  {s}: no support plane found; the object is all depth near the cameras' gaze"
             for s, c in crops.items()])


# ----------------------------------------------------------------------------------------- reconstruct
@app.command()
def reconstruct(
    capture: Optional[Path] = typer.Argument(None, help="Capture folder [default: the bundled assets/demo_capture]."),
    out: Path = typer.Option(DEFAULT_TWIN_DIR, "--out", help="Twin folder to write (replaced whole; `twin export` reads ./twin_out)."),
    profile: str = typer.Option("cpu", "--profile", help="cpu (default, minutes on 2 cores), paper (the paper's schedule, for a GPU) or tiny (seconds; tests)."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    seed: int = typer.Option(0, "--seed", help="Seeds sampling, initialisation and view order."),
    masks: Optional[Path] = typer.Option(None, "--masks", help="Folder of your own per-view part masks ({state}/{split}/NNNN.npy or .png)."),
    labels: str = typer.Option("auto", "--labels", help="Where part labels come from: auto, capture, consistency, motion."),
    parts_options: Optional[Path] = typer.Option(None, "--parts-options", help="JSON file of part-label thresholds: {\"motion\": {...}, \"masks\": {...}} with fields of recon/parts/config.py (MotionConfig, MaskConfig); the rest keep their defaults."),
    no_sparsity: bool = typer.Option(False, "--no-sparsity", help="Ablation: no KNN sparsity term."),
    no_trajectory: bool = typer.Option(False, "--no-trajectory", help="Ablation: no trajectory loss."),
    no_part_init: bool = typer.Option(False, "--no-part-init", help="Ablation: part weights start uniform, not from the masks."),
    no_motion_init: bool = typer.Option(False, "--no-motion-init", help="Ablation: every motion base starts at the identity."),
    pose_noise_deg: float = typer.Option(0.0, "--pose-noise-deg", help="How far the capture's camera rotations may be off (std, deg): above 0 each state's views are registered to each other on their depth and shading before the part labels, and after training the other state's views onto the canonical state's static part (docs/robustness.md)."),
    pose_noise_mm: float = typer.Option(0.0, "--pose-noise-mm", help="How far the capture's camera positions may be off (std, mm): above 0 the poses are refined (see --pose-noise-deg)."),
    pose_frame: str = typer.Option("auto", "--pose-frame", help="The frame the registered views of a state keep (their common offset is invisible to the depth): mean (the given poses' mean: right for independent errors), first (the first view's: right for odometry, whose error grows from its first frame) or auto (first where the corrections drift along the views' order, else mean)."),
    unregistered: bool = typer.Option(False, "--unregistered", help="The two states are separate recordings whose frames are unrelated: register the end recording to the start one first (also done when the capture's capture.json says state_frames separate, as `twin import` writes for phone recordings)."),
    corrected_capture: Optional[Path] = typer.Option(None, "--corrected-capture", help="Also write the training views with the refined camera poses here, as a capture (replaced whole)."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Reconstruct a simulation-ready twin (part meshes, joints, limits) from a two-state RGB-D capture."""
    from twin.app import pipeline

    capture = capture or pipeline.BUNDLED_CAPTURE
    if not capture.exists():
        raise TwinError(f"{capture}: no such capture folder")
    pipeline.check_device(device)
    pipeline.check_labels(labels, masks)
    parts_cfg = pipeline.read_parts_options(parts_options)
    pipeline.check_pose_noise(pose_noise_deg, pose_noise_mm, pose_frame)
    cfg = pipeline.recon_config(profile, use_sparsity=not no_sparsity, use_trajectory=not no_trajectory,
                                use_part_init=not no_part_init, motion_init=not no_motion_init,
                                pose_sigma_deg=pose_noise_deg, pose_sigma_mm=pose_noise_mm, register_frame=pose_frame)
    pipeline.check_out(out, capture, masks)
    if corrected_capture is not None:
        pipeline.check_out(corrected_capture, capture, masks, out)
    cap = pipeline.load_capture(capture)  # test views and gt/ are never read here
    if unregistered:
        cap.state_frames = "separate"
    with _status("registering the end recording to the start recording" if cap.state_frames == "separate" else
                 "registering the camera poses" if cfg.registers_views else "reading the depth"):
        cap = pipeline.prepare_capture(cap, cfg, seed, part_ids=labels == "capture" and masks is None)
    with _status("finding the part labels"):
        part_labels = pipeline.find_labels(cap, labels, masks, parts_cfg)
    with _progress() as prog:
        task = prog.add_task("reconstructing", total=cfg.warmup_steps + cfg.soft_steps + cfg.hard_steps)
        rec = pipeline.run_reconstruction(cap, part_labels, cfg, device, seed, _stage_reporter(prog, task), out)
    if corrected_capture is not None:
        pipeline.write_corrected_capture(cap, rec.log, corrected_capture)
    dt = rec.seconds
    tw = rec.twin
    summary = {"out": str(out), "name": tw.name, "parts": len(tw.parts), "canonical_state": tw.canonical_state,
               "part_labels": part_labels.source, "seconds": round(dt, 1),
               "joints": [{"name": j.name, "type": j.type, "axis": [round(float(v), 5) for v in j.axis],
                           "origin": [round(float(v), 5) for v in j.origin], "states": j.states,
                           "limits": [j.lower, j.upper]} for j in tw.joints]}
    lines = [f"wrote {out} ({len(tw.parts)} parts, labels: {part_labels.source}, canonical state {tw.canonical_state}) "
             f"in {dt:.0f} s"]
    for j in tw.joints:
        unit = "deg" if j.type == "revolute" else "m"
        moved = {k: (f"{v * 57.29578:.1f}" if j.type == "revolute" else f"{v:.3f}") for k, v in j.states.items()}
        lines.append(f"  {j.name}: {j.type}, axis {np.round(j.axis, 3).tolist()}, states {moved} {unit}")
    lines += [f"  note: {n}" for n in part_labels.notes]
    _emit(summary, as_json, lines)


# ----------------------------------------------------------------------------------------- export
@app.command("export")
def export_cmd(
    source: Optional[Path] = typer.Argument(None, help="Twin folder (default: twin reconstruct's output, ./twin_out) or a .urdf file."),
    fmt: str = typer.Option("all", "--format", help="urdf, mjcf, usd or all (comma-separated list accepted)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder [default: SOURCE/export], replaced whole; each format gets a subfolder."),
    density: Optional[float] = typer.Option(None, "--density", help="kg/m^3 for every part without its own [default: 600]."),
    total_mass: Optional[float] = typer.Option(None, "--total-mass", help="Scale densities so the object weighs this (kg)."),
    collision: str = typer.Option("coacd", "--collision", help="coacd (per-part convex decomposition) or hull (one hull per part)."),
    threshold: Optional[float] = typer.Option(None, "--coacd-threshold", help="CoACD concavity threshold [default: 0.05]."),
    max_hulls: Optional[int] = typer.Option(None, "--max-hulls", help="CoACD cap on convex pieces per part [default: none]."),
    preprocess: str = typer.Option("auto", "--preprocess", help="CoACD preprocessing: auto (off for closed meshes), on, off."),
    fast: bool = typer.Option(False, "--fast", help="Coarser, ~4x faster CoACD search (previews, tests)."),
    timeout: float = typer.Option(300.0, "--timeout", help="Seconds per part before falling back to its convex hull."),
    jobs: Optional[int] = typer.Option(None, "--jobs", help="Parts decomposed at once [default: one per core]."),
    no_cache: bool = typer.Option(False, "--no-cache", help="Do not read or write the caches (whole exports, decompositions, carving)."),
    options_file: Optional[Path] = typer.Option(None, "--options", help="JSON file of export options (joint dynamics, per-part density/mass)."),
    scale: Optional[float] = typer.Option(None, "--scale", help="A URDF source's lengths times this, to metres (dataset models are size-normalised) [default: 1]."),
    as_json: bool = typer.Option(False, "--json", help="Print the export summary as JSON."),
) -> None:
    """Export a twin (or a URDF) to URDF, MJCF and USD with convex collision and real mass properties."""
    from export.options import CollisionOptions, ExportOptions, read_options_file
    from twin.app import pipeline

    source = source or DEFAULT_TWIN_DIR  # a missing one is refused by pipeline.export, before any work
    formats = pipeline.formats_from(fmt)
    out = out or pipeline.default_export_dir(source)
    if collision not in ("coacd", "hull") or preprocess not in ("auto", "on", "off"):
        raise TwinError("--collision takes coacd or hull; --preprocess takes auto, on or off")
    for name, val, ok, want in (("--timeout", timeout, timeout > 0, "a positive number of seconds"),
                                ("--jobs", jobs, jobs is None or jobs >= 1, "at least 1"),
                                ("--max-hulls", max_hulls, max_hulls is None or max_hulls >= 1, "at least 1"),
                                ("--coacd-threshold", threshold, threshold is None or 0 < threshold <= 1, "in (0, 1]")):
        if not ok:
            raise TwinError(f"{name}: got {val}; expected {want}")
    base = CollisionOptions.fast() if fast else CollisionOptions()
    copts = CollisionOptions(**{**base.__dict__, "method": collision, "preprocess": preprocess, "timeout_s": timeout,
                                "jobs": jobs, **({"threshold": threshold} if threshold is not None else {}),
                                **({"max_convex_hull": max_hulls} if max_hulls is not None else {}),
                                **({"cache_dir": None} if no_cache else {})})
    opts = ExportOptions(collision=copts)
    if options_file is not None:
        opts = read_options_file(options_file, opts)
    if density is not None:
        if density <= 0:
            raise TwinError("--density must be positive")
        opts.density = density
    if total_mass is not None:
        if total_mass <= 0:
            raise TwinError("--total-mass must be positive")
        opts.total_mass = total_mass
    if scale is not None and source.suffix.lower() != ".urdf":
        raise TwinError("--scale applies to a .urdf source only (a twin is in metres already)")
    with _progress() as prog:
        task = prog.add_task("convex decomposition", total=None)
        result = pipeline.export(source, out, formats, opts, _part_reporter(prog, task), scale)
    summary = result.summary()
    fallbacks = [p for p in summary["parts"] if p["decomposition"] == "hull-fallback"]
    lines = [f"{f.upper():5s} {path}" for f, path in result.files.items()]
    lines.append(f"{len(summary['parts'])} parts, {sum(p['convex_pieces'] for p in summary['parts'])} convex pieces, "
                 f"{summary['total_mass_kg']:.3g} kg, {result.seconds:.1f} s")
    lines += [f"note: {n}" for n in summary["notes"]]
    if fallbacks:
        lines.append(f"WARNING: {len(fallbacks)} part(s) fell back to a single convex hull: "
                     f"{', '.join(p['name'] for p in fallbacks)} (see notes)")
    _emit(summary, as_json, lines)


# ----------------------------------------------------------------------------------------- validate
@app.command()
def validate(
    path: Path = typer.Argument(..., help="An exported .urdf/.xml/.usda file or a folder of exports."),
    twin: Optional[Path] = typer.Option(None, "--twin", help="The twin the exports came from (checks structure and poses against it)."),
    capture: Optional[Path] = typer.Option(None, "--capture", help="The capture: posed geometry is compared with its depth."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the report as JSON to this file ('-' for stdout)."),
    seed: int = typer.Option(0, "--seed", help="Seeds the random joint pushes of the stability rollout."),
    thresholds: Optional[Path] = typer.Option(None, "--thresholds", help="JSON object of thresholds to change (fields of sim_tests.checks.Thresholds, e.g. {\"penetration\": 0.005})."),
) -> None:
    """Load every export in MuJoCo, PyBullet, yourdfpy, usd-core and newton and check it (exit 1 on a failed check)."""
    from sim_tests.checks import Thresholds
    from twin.app import pipeline

    tol = None if thresholds is None else Thresholds.from_file(thresholds)
    report = pipeline.validate(path, twin=twin, capture=capture, seed=seed, thresholds=tol)
    if json_out is not None and str(json_out) == "-":
        print(report.dumps())
    else:
        print(report.table())
        if json_out is not None:
            from twin.atomic import atomic_write_text

            atomic_write_text(json_out, report.dumps() + "\n")
    if not report.ok:
        raise typer.Exit(1)


# ----------------------------------------------------------------------------------------- scene
@app.command()
def scene(
    spec: Path = typer.Argument(..., help="Scene spec (JSON): items (twin export folders, robot MJCF/URDF/USD files) with poses, tables, floor."),
    out: Path = typer.Option(..., "--out", help="Scene folder to write (replaced whole): scene.xml, scene.usda, twin_scene.json."),
    check: bool = typer.Option(True, "--validate/--no-validate", help="Validate the scene once written (exit 1 on a failed check)."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Place twins, robots and tables on a floor: one MJCF (each item attached under NAME/) and one USD
    stage that references each twin's USD. Paths in the spec are relative to the spec file."""
    from twin.app import pipeline

    scn = pipeline.Scene.load(spec)
    pipeline.check_out(out, spec, *[i.mjcf for i in scn.items], *[i.usd for i in scn.items])
    files = scn.write(out)
    rep = pipeline.validate(out) if check else None
    summary = {"out": str(out), "files": {k: str(v) for k, v in files.items()},
               "items": [i.name for i in scn.items], "tables": [t.name for t in scn.tables],
               "validated": None if rep is None else rep.ok,
               "failed": [] if rep is None else [f"{c.check} ({c.simulator})" for c in rep.failures]}
    lines = [f"{k.upper():5s} {v}" for k, v in files.items()]
    lines.append(f"{len(scn.items)} items ({', '.join(i.name for i in scn.items)}), {len(scn.tables)} tables")
    if rep is not None:
        lines.append(rep.table())
    _emit(summary, as_json, lines)
    if rep is not None and not rep.ok:
        raise typer.Exit(1)


# ----------------------------------------------------------------------------------------- eval
@app.command("eval")
def eval_cmd(
    twin: Path = typer.Argument(..., help="The reconstructed twin folder."),
    gt: Path = typer.Option(..., "--gt", help="The capture folder holding gt/ (trans.json and per-state meshes)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the metrics as JSON to this file ('-' for stdout)."),
    samples: int = typer.Option(10000, "--samples", help="Points sampled per mesh for Chamfer distances."),
) -> None:
    """Score a twin against ground truth with the peers' metrics (axis angle/position, part motion, CD-s/m/w)."""
    from recon.evaluate import evaluate, format_table
    from twin.model import Twin

    result = evaluate(Twin.load(twin), gt, n_samples=samples)
    if json_out is not None and str(json_out) == "-":
        print(json.dumps(result, indent=2))
        return
    print(format_table(result))
    if json_out is not None:
        from twin.atomic import atomic_write_text

        atomic_write_text(json_out, json.dumps(result, indent=2) + "\n")


# ----------------------------------------------------------------------------------------- report
@app.command()
def report(
    twin: Path = typer.Argument(DEFAULT_TWIN_DIR, help="The twin folder [default: ./twin_out]."),
    capture: Optional[Path] = typer.Option(None, "--capture", help="The capture: input views, labels, and metrics if it has gt/."),
    out: Optional[Path] = typer.Option(None, "--out", help="PNG to write [default: TWIN/report.png]."),
    mjcf: Optional[Path] = typer.Option(None, "--mjcf", help="The exported MJCF to render [default: TWIN/export/mjcf/NAME.xml]."),
) -> None:
    """One PNG: input views, part labels, parts with joint axes, the MJCF in MuJoCo at both states, metrics."""
    from twin.app.report import make_report

    print(f"wrote {make_report(twin, capture, out, mjcf)}")


# ----------------------------------------------------------------------------------------- demo
@app.command()
def demo(
    out: Path = typer.Option(Path("twin_demo"), "--out", help="Folder for everything the demo writes."),
    capture: Optional[Path] = typer.Option(None, "--capture", help="Capture [default: the bundled assets/demo_capture]."),
    profile: str = typer.Option("cpu", "--profile", help="Reconstruction profile (cpu, paper, tiny)."),
) -> None:
    """Reconstruct the bundled capture, export URDF/MJCF/USD, validate in the simulators, draw the report."""
    from twin.app import pipeline
    from twin.app.report import make_report
    from twin.atomic import atomic_directory

    capture = capture or pipeline.BUNDLED_CAPTURE
    if not capture.exists():
        raise TwinError(f"{capture}: no such capture folder (the bundled one is made by `make assets`)")
    pipeline.check_out(out, capture)
    t0 = time.perf_counter()
    cfg = pipeline.recon_config(profile)
    cap = pipeline.prepare_capture(pipeline.load_capture(capture), cfg)
    labels = pipeline.find_labels(cap)
    with atomic_directory(out, command="twin demo") as tmp:  # the whole folder appears at the end, or nothing

        def shown(p: Path) -> Path:
            """Where a file being written into the temporary folder will be once the demo is done."""
            return out / Path(p).relative_to(tmp)

        print(f"[1/4] reconstructing {capture} ({labels.n_parts} parts, labels: {labels.source}, profile {profile})",
              flush=True)
        twin_dir = tmp / "twin"
        with _progress() as prog:
            task = prog.add_task("reconstructing", total=cfg.warmup_steps + cfg.soft_steps + cfg.hard_steps)
            rec = pipeline.run_reconstruction(cap, labels, cfg, progress=_stage_reporter(prog, task), out=twin_dir)
        print(f"      twin: {shown(twin_dir)} ({time.perf_counter() - t0:.0f} s)", flush=True)
        print("[2/4] exporting URDF, MJCF and USD (per-part convex decomposition)", flush=True)
        with _progress() as prog:
            task = prog.add_task("convex decomposition", total=len(rec.twin.parts))
            res = pipeline.export(rec.twin, twin_dir / "export", progress=_part_reporter(prog, task))
        for f, p in res.files.items():
            print(f"      {f}: {shown(p)}")
        print("[3/4] validating in MuJoCo, PyBullet, yourdfpy, usd-core and newton", flush=True)
        rep = pipeline.validate(twin_dir / "export", twin=rec.twin, capture=capture)
        (tmp / "validation.json").write_text(rep.dumps() + "\n")
        print(f"      {'PASS' if rep.ok else 'FAIL'}: {len(rep.checks) - len(rep.failures)}/{len(rep.checks)} checks "
              f"passed -> {out / 'validation.json'}")
        for c in rep.failures:
            print(f"      failed: {c.check} ({c.simulator}) {c.value} > {c.threshold} {c.unit} {c.detail}")
        print("[4/4] drawing the report", flush=True)
        png = make_report(twin_dir, capture, tmp / "report.png", res.files["mjcf"], labels.labels)
        print(f"      report: {shown(png)}")
        mjcf_file = shown(res.files["mjcf"])
    print(f"done in {time.perf_counter() - t0:.0f} s. The validated MJCF: {mjcf_file}")
    if not rep.ok:
        raise typer.Exit(1)


# ----------------------------------------------------------------------------------------- bench
@app.command()
def bench(
    suite: str = typer.Option("small", "--suite", help="smoke (2 objects, to try a set-up), small (8 objects, tens of minutes on 2 cores) or full (90 objects, the MPArt-90 protocol's composition)."),
    seeds: int = typer.Option(1, "--seeds", help="Reconstruction seeds per object (the paper averages 3)."),
    jobs: int = typer.Option(1, "--jobs", help="Objects run in parallel processes on this machine (cores are split between them)."),
    ray: Optional[str] = typer.Option(None, "--ray", metavar="[ADDRESS]", help="Run the objects as Ray tasks: a local Ray when no ADDRESS is given, else the cluster at ADDRESS (ray://HEAD:10001, or auto on a cluster node); see docs/bench.md."),
    ray_cpus: int = typer.Option(2, "--ray-cpus", help="Cores each Ray task (one object) asks for."),
    out: Path = typer.Option(Path("bench_out/bench"), "--out", help="Output folder (results.md, results.json, error_vs_parts.png)."),
    seed: int = typer.Option(0, "--seed", help="The suite's seed: the same seed gives the same objects."),
    profile: str = typer.Option("cpu", "--profile", help="Reconstruction profile."),
) -> None:
    """Synthesize a suite, reconstruct, evaluate, export and validate every object; the paper's table.
    Objects already done in --out (same profile) are kept, so an interrupted run resumes."""
    from twin.app.bench import local_runner, ray_runner, run_bench

    if suite not in ("smoke", "small", "full"):
        raise TwinError(f"--suite: got {suite!r}; expected smoke, small or full")
    if seeds < 1 or jobs < 1 or ray_cpus < 1:
        raise TwinError("--seeds, --jobs and --ray-cpus must be at least 1")
    if ray is not None and jobs != 1:
        raise TwinError("--jobs is for one machine; with --ray, Ray places the objects (--ray-cpus cores each)")
    runner = local_runner(jobs) if ray is None else ray_runner(None if ray == LOCAL_RAY else ray, ray_cpus)

    def on_done(i, n, row):
        status = row["error"] or ("validated" if row.get("validated") else "NOT validated")
        print(f"[{i}/{n}] {row['object']} r{row['run_seed']}: {row['wall_s']} s, {status}", flush=True)

    res = run_bench(suite, seeds, jobs, out, profile, seed, on_done, runner)
    print((Path(res["out"]) / "results.md").read_text())


# ----------------------------------------------------------------------------------------- entry
LOCAL_RAY = "local"  # what a bare `--ray` stands for


def _bare_ray(argv: list[str]) -> list[str]:
    """``--ray`` with no ADDRESS after it (last, or before another option) means a local Ray."""
    out = []
    for k, a in enumerate(argv):
        out.append(a)
        if a == "--ray" and (k + 1 == len(argv) or argv[k + 1].startswith("-")):
            out.append(LOCAL_RAY)
    return out


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code. SIGINT and SIGTERM unwind the command (temporary folders removed,
    CoACD workers killed, an output folder left as it was) and exit 128 + the signal number."""
    import signal
    import warnings

    # Libraries' warnings (trimesh's RuntimeWarnings on degenerate input, newton's on USD joints) are not for
    # the user's terminal: what matters reaches them as twin's own errors, notes and failed checks.
    warnings.filterwarnings("ignore", module=r"(?!(twin|recon|export|sim_tests)(\.|$))")
    handlers = {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        app(args=_bare_ray(list(sys.argv[1:] if argv is None else argv)), prog_name="twin")
    except SystemExit as exc:  # click's own exits: --help (0), usage errors (2), typer.Exit(code)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except TwinError as exc:
        print(f"twin: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (Interrupted, KeyboardInterrupt) as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
        print(f"twin: interrupted by {signal.Signals(signum).name}; nothing half-written was kept", file=sys.stderr)
        return 128 + int(signum)
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
    return 0


if __name__ == "__main__":
    sys.exit(main())
