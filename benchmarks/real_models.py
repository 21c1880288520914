"""Real object models end to end: `twin synth --urdf`, `twin export` and `twin validate` on a folder
of PartNet-Mobility-style models (one sub-folder per model, each with its ``mobility.urdf``).

    python benchmarks/real_models.py DIR [--scale S] [--out bench_out/real_models]
    python benchmarks/real_models.py DIR --reconstruct [--views 40 --resolution 128 --labels capture]
        [--nuisances all]

The first form checks intake: synth (8 views, 64 px), export, validate. ``--reconstruct`` renders each
model at the given resolution and views per state, runs `twin reconstruct` (capture labels by
default: `twin synth`'s labels are perfect ones) and scores the twin with `twin eval` against the
model's own ground truth. ``--nuisances all`` renders issue 25's sensor nuisances all at once (depth
noise 2 mm at 1 m growing with depth squared, 5 % holes, flying pixels, pose noise 0.5 deg / 5 mm, the
end state as a second, unregistered recording) and states the pose noise to the reconstruction. One table row per model, failures listed with their one-line error, never dropped. The models
themselves are not in the repository (their terms forbid redistribution); say where they came
from when you publish the table.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from robustness import NUISANCES  # noqa: E402 - the one list of the nuisance sets

# `twin synth` flag of each SynthOptions field of a nuisance set; the pose noise is also stated to
# `twin reconstruct` (its pose refinement, as robustness.py's "refinement on").
SYNTH_FLAGS = {"depth_noise_mm": "--depth-noise", "depth_holes": "--depth-holes", "flying_pixels": "--flying-pixels",
               "pose_noise_deg": "--pose-noise-deg", "pose_noise_mm": "--pose-noise-mm", "unregistered": "--unregistered"}
STATED_FLAGS = ("pose_noise_deg", "pose_noise_mm")
NUISANCE_SETS = ("none", "all")


def nuisance_flags(name: str) -> tuple[list[str], list[str]]:
    """`twin synth` and `twin reconstruct` flags of robustness.py's nuisance set ``name``."""
    synth, recon = [], []
    for key, value in NUISANCES[name].items():
        flag = [SYNTH_FLAGS[key]] if value is True else [SYNTH_FLAGS[key], f"{value:g}"]
        synth += flag
        if key in STATED_FLAGS:
            recon += flag
    return synth, recon


def _twin(*args: str, timeout: float = 3600) -> tuple[int, str, str, float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "twin.app.cli", *args], capture_output=True, text=True, timeout=timeout,
                       cwd=ROOT)
    return r.returncode, r.stdout, r.stderr, time.perf_counter() - t0


def _last_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1][:160] if lines else ""


def run_model(urdf: Path, out: Path, scale: float) -> dict:
    row: dict = {"model": urdf.parent.name}
    meta = urdf.parent / "meta.json"
    if meta.exists():
        row["category"] = json.loads(meta.read_text()).get("model_cat", "")
    code, so, se, dt = _twin("synth", "--urdf", str(urdf), "--scale", str(scale), "--out", str(out / "capture"),
                             "--views", "8", "--test-views", "2", "--resolution", "64", "--json")
    row["synth"] = "ok" if code == 0 else f"exit {code}: {_last_line(se)}"
    row["synth_s"] = round(dt, 1)
    if code == 0:
        row["parts"] = json.loads(so)["parts"]
    code, so, se, dt = _twin("export", str(urdf), "--scale", str(scale), "--out", str(out / "export"), "--json")
    row["export"] = "ok" if code == 0 else f"exit {code}: {_last_line(se)}"
    row["export_s"] = round(dt, 1)
    if code == 0:
        summary = json.loads(so)
        row["mass_kg"] = {p["name"]: round(p["mass_kg"], 2) for p in summary["parts"]}
        row["total_kg"] = round(summary["total_mass_kg"], 1)
        row["pieces"] = sum(p["convex_pieces"] for p in summary["parts"])
        row["fallbacks"] = [p["name"] for p in summary["parts"] if p["decomposition"] == "hull-fallback"]
        code, so, se, dt = _twin("validate", str(out / "export"), "--json", str(out / "validate.json"))
        row["validate"] = "pass" if code == 0 else f"FAIL: {_last_line(so + se)}"
        row["validate_s"] = round(dt, 1)
        if code != 0 and (out / "validate.json").exists():
            rep = json.loads((out / "validate.json").read_text())
            row["failed_checks"] = [f"{c['check']} {c['simulator']}" for c in rep.get("checks", [])
                                    if c.get("status") == "fail"]
    return row


def reconstruct_model(urdf: Path, out: Path, scale: float, views: int, resolution: int, labels: str,
                      seed: int, nuisances: str = "none") -> dict:
    """Render, reconstruct and score one model; ``row['metrics']`` is `twin eval`'s mean over joints."""
    row: dict = {"model": urdf.parent.name}
    meta = urdf.parent / "meta.json"
    if meta.exists():
        row["category"] = json.loads(meta.read_text()).get("model_cat", "")
    cap = out / "capture"
    synth_flags, recon_flags = nuisance_flags(nuisances)
    code, so, se, dt = _twin("synth", "--urdf", str(urdf), "--scale", str(scale), "--out", str(cap), "--seed", str(seed),
                             "--views", str(views), "--test-views", "4", "--resolution", str(resolution), "--json",
                             *synth_flags)
    row["synth"] = "ok" if code == 0 else f"exit {code}: {_last_line(se)}"
    if code != 0:
        return row
    row["parts"] = json.loads(so)["parts"]
    code, so, se, dt = _twin("reconstruct", str(cap), "--labels", labels, "--seed", str(seed), "--out", str(out / "twin"),
                             "--json", *recon_flags)
    row["reconstruct"] = "ok" if code == 0 else f"exit {code}: {_last_line(se)}"
    row["reconstruct_s"] = round(dt, 1)
    if code != 0:
        return row
    code, so, se, dt = _twin("eval", str(out / "twin"), "--gt", str(cap), "--json", "-")
    row["eval"] = "ok" if code == 0 else f"exit {code}: {_last_line(se)}"
    if code == 0:
        res = json.loads(so)
        row.update(metrics=res["mean"], types_correct=res["types_correct"], part_count=res["part_count"],
                   joints=res["joints"])
    return row


def _recon_table(rows: list[dict]) -> list[str]:
    keys = ("axis_ang", "axis_pos", "part_motion", "cd_s", "cd_m", "cd_w")
    lines = ["| model | category | parts | reconstruct (s) | joint types right | " + " | ".join(keys) + " |",
             "|---|---|---|---|---|" + "---|" * len(keys)]
    for r in rows:
        m = r.get("metrics", {})
        cells = [f"{m[k]:.3f}" if isinstance(m.get(k), (int, float)) else "-" for k in keys]
        status = r.get("reconstruct_s", "-") if r.get("reconstruct") == "ok" else r.get("reconstruct", r["synth"])
        lines.append(f"| {r['model']} | {r.get('category', '')} | {r.get('parts', '-')} | {status} | "
                     f"{r.get('types_correct', '-')} | " + " | ".join(cells) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", type=Path, help="folder of model folders, each with a mobility.urdf")
    ap.add_argument("--scale", type=float, default=1.0, help="lengths times this, to metres")
    ap.add_argument("--out", type=Path, default=ROOT / "bench_out" / "real_models")
    ap.add_argument("--reconstruct", action="store_true", help="render, reconstruct and score each model")
    ap.add_argument("--views", type=int, default=40, help="training views per state (with --reconstruct)")
    ap.add_argument("--resolution", type=int, default=128, help="image size in pixels (with --reconstruct)")
    ap.add_argument("--labels", default="capture", help="`twin reconstruct --labels` (with --reconstruct)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the rendering and the reconstruction")
    ap.add_argument("--nuisances", default="none", choices=NUISANCE_SETS,
                    help="sensor nuisances rendered and stated (with --reconstruct; all: issue 25's set at once)")
    args = ap.parse_args()
    urdfs = sorted(args.models.glob("*/mobility.urdf"))
    if not urdfs:
        print(f"{args.models}: no */mobility.urdf", file=sys.stderr)
        return 2
    started = datetime.now(timezone.utc).isoformat(timespec="minutes")
    cpu = platform.processor() or platform.machine()
    if args.reconstruct:
        return _main_reconstruct(args, urdfs, started, cpu)
    rows = []
    for k, urdf in enumerate(urdfs):
        print(f"[{k + 1}/{len(urdfs)}] {urdf.parent.name}", flush=True)
        rows.append(run_model(urdf, args.out / urdf.parent.name, args.scale))
        print("   ", json.dumps(rows[-1]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"\nMachine: {platform.node()} ({cpu}), started {started}. "
          f"`python benchmarks/real_models.py {args.models} --scale {args.scale:g}`\n")
    print("| model | category | parts | synth | export | total mass (kg) | per part (kg) | convex pieces | validate |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        per = ", ".join(f"{n} {m}" for n, m in r.get("mass_kg", {}).items())
        val = r.get("validate", "-")
        if r.get("failed_checks"):
            val += " (" + "; ".join(r["failed_checks"]) + ")"
        print(f"| {r['model']} | {r.get('category', '')} | {r.get('parts', '-')} | {r['synth']} ({r['synth_s']} s) | "
              f"{r['export']} ({r['export_s']} s) | {r.get('total_kg', '-')} | {per} | {r.get('pieces', '-')} | {val} |")
    failed = [r["model"] for r in rows if r["synth"] != "ok" or r["export"] != "ok" or r.get("validate") != "pass"]
    print(f"\nfailed: {failed or 'none'}")
    return 1 if failed else 0


def _main_reconstruct(args, urdfs: list[Path], started: str, cpu: str) -> int:
    rows = []
    for k, urdf in enumerate(urdfs):
        print(f"[{k + 1}/{len(urdfs)}] {urdf.parent.name}: synth, reconstruct, eval", flush=True)
        rows.append(reconstruct_model(urdf, args.out / urdf.parent.name, args.scale, args.views, args.resolution,
                                      args.labels, args.seed, args.nuisances))
        print("   ", json.dumps({k: v for k, v in rows[-1].items() if k != "joints"}), flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results_reconstruct.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"\nMachine: {platform.node()} ({cpu}), started {started}. `python benchmarks/real_models.py {args.models} "
          f"--scale {args.scale:g} --reconstruct --views {args.views} --resolution {args.resolution} "
          f"--labels {args.labels} --seed {args.seed} --nuisances {args.nuisances}`\n")
    print("\n".join(_recon_table(rows)))
    failed = [r["model"] for r in rows if r.get("eval") != "ok"]
    print(f"\nfailed: {failed or 'none'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
