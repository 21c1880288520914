"""The ``twin`` command line.

Every command: ``--help``; exit 0 on success, 2 on unusable input with a one-line reason (no stack
trace for a user's mistake), 1 when a check fails (``twin validate``).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional

import typer

from twin.errors import TwinError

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
    pose_noise_deg: float = typer.Option(0.0, "--pose-noise-deg", help="Camera rotation error std written to the capture (deg)."),
    pose_noise_mm: float = typer.Option(0.0, "--pose-noise-mm", help="Camera position error std written to the capture (mm)."),
    paper: bool = typer.Option(False, "--paper", help="The MPArt-90 protocol: 800x800, 100 train + 20 test views per state."),
    list_: bool = typer.Option(False, "--list", help="Print the category names, one per line, and exit."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
) -> None:
    """Generate a two-state RGB-D capture of an articulated object, with exact ground truth (gt/)."""
    from twin.synth.objects import category_names, draw_states, make_object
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
                        depth_holes=depth_holes, pose_noise_deg=pose_noise_deg, pose_noise_mm=pose_noise_mm, seed=seed)
    for name, val, lo in (("--views", opts.views, 1), ("--test-views", opts.test_views, 0), ("--resolution", opts.resolution, 16)):
        if val < lo:
            raise TwinError(f"{name}: got {val}; expected at least {lo}")
    if not 0 <= depth_holes < 1 or depth_noise < 0 or pose_noise_deg < 0 or pose_noise_mm < 0:
        raise TwinError("noise options must be >= 0 and --depth-holes below 1")
    t0 = time.perf_counter()
    if urdf is not None:
        from twin.urdf_import import load_urdf
        import numpy as np

        twin = load_urdf(urdf)
        if parts is not None and parts != len(twin.parts):
            raise TwinError(f"--parts {parts}: the URDF {urdf} has {len(twin.parts)} parts")
        if not twin.movable_joints:
            raise TwinError(f"{urdf}: the URDF has no movable joint to articulate")
        draw_states(twin, np.random.default_rng([seed, 3]))
        twin.provenance.update({"seed": seed})
    else:
        twin = make_object(category, parts, seed)
    _check_replaceable(out)
    with _progress() as prog:
        task = prog.add_task(f"rendering {twin.name}", total=2 * (opts.views + opts.test_views))
        synthesize(twin, out, opts, progress=lambda d, t: prog.update(task, completed=d))
    dt = time.perf_counter() - t0
    _emit({"out": str(out), "name": twin.name, "parts": len(twin.parts), "joints": len(twin.movable_joints),
           "views_per_state": opts.views, "test_views_per_state": opts.test_views, "resolution": opts.resolution,
           "masks": masks, "seconds": round(dt, 3)}, as_json,
          [f"wrote {out} ({twin.name}: {len(twin.parts)} parts, {opts.views}+{opts.test_views} views per state at "
           f"{opts.resolution}px, masks {masks}) in {dt:.1f} s", f"ground truth: {out}/gt/ (twin: {out}/gt/twin/)"])


def _check_replaceable(out: Path) -> None:
    """Refuse to replace a non-empty folder that twin did not write (a typo must not erase a home folder)."""
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not _written_by_twin(out))):
        raise TwinError(f"{out}: exists and was not written by twin; choose another --out or remove it")


def _written_by_twin(folder: Path) -> bool:
    marks = ("gt/synth.json", "twin.json", "export.json", "transforms_train_start.json", "report.json")
    return any((folder / m).exists() for m in marks)


# ----------------------------------------------------------------------------------------- entry
def main(argv: list[str] | None = None) -> int:
    try:
        app(args=argv, prog_name="twin")
    except SystemExit as exc:  # click's own exits: --help (0), usage errors (2), typer.Exit(code)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except TwinError as exc:
        print(f"twin: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("twin: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
