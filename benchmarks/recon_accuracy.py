"""Reconstruction accuracy and wall time on `twin synth` objects (the acceptance of the reconstruct issue).

For each object group and seed: synthesize the capture (default CPU size: 128 px, 32 views per
state), reconstruct it with the given profile, score it with `twin eval`'s metrics, and time it.
Writes a JSON file and a markdown table (means over seeds per group, and every run).

    python benchmarks/recon_accuracy.py --groups acceptance --seeds 3 --out bench_out/recon
    python benchmarks/recon_accuracy.py --groups large --seeds 1 --out bench_out/recon_large
    python benchmarks/recon_accuracy.py --groups ablation --seeds 1 --out bench_out/ablation

Configurations side by side in one run (each ``--variant NAME:field=value,...`` is a set of
:class:`recon.config.ReconConfig` overrides; without any, the profile as it is):

    python benchmarks/recon_accuracy.py --groups acceptance --variant now: \
        --variant before:max_gaussians=20000,warmup_steps=600 --out bench_out/recon_cmp
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import common

GROUPS = {
    "acceptance": [
        ("2-part revolute", "microwave", 2),
        ("2-part prismatic", "table", 2),
        ("3-part", "storage", 3),
        ("5-part", "storage", 5),
    ],
    "large": [("10-part", "storage", 10), ("20-part", "storage", 20)],
    "ablation": [("3-part", "storage", 3)],
    "10-part": [("10-part", "storage", 10)],
    "20-part": [("20-part", "storage", 20)],
}
ABLATIONS = {  # the full method's row is the acceptance group's run of the same object and seed
    "w/o sparsity": {"use_sparsity": False},
    "w/o trajectory": {"use_trajectory": False},
    "w/o part init": {"use_part_init": False},
    "w/o motion init": {"motion_init": False},
}


def parse_variant(text: str) -> tuple[str, dict]:
    """``NAME:field=value,field=value`` -> (NAME, overrides) (:func:`common.config_overrides`)."""
    name, _, body = text.partition(":")
    if not name:
        raise argparse.ArgumentTypeError(f"--variant {text!r}: expected NAME:field=value,...")
    return name, common.config_overrides(body)


def machine() -> str:
    import torch

    from twin.app.bench import machine as host

    return f"{host()}, torch {torch.__version__} ({torch.get_num_threads()} threads)"


def ensure_capture(category: str, parts: int, seed: int, work: Path) -> Path:
    return common.ensure_capture(category, parts, seed, work / f"{category}_{parts}p_s{seed}")


def run_one(category: str, parts: int, seed: int, profile: str, work: Path, overrides: dict) -> dict:
    from recon.evaluate import evaluate
    from twin.app import pipeline

    cap_dir = ensure_capture(category, parts, seed, work)
    cfg = pipeline.recon_config(profile, **overrides)
    cap = pipeline.prepare_capture(pipeline.load_capture(cap_dir), cfg, seed)
    out_dir = work / "twins" / f"{cap_dir.name}_{'_'.join(f'{k}{v}' for k, v in overrides.items()) or 'full'}"
    rec = pipeline.run_reconstruction(cap, pipeline.find_labels(cap, "capture"), cfg, seed=seed, out=out_dir)
    wall = rec.seconds
    res = evaluate(rec.twin, cap_dir)
    return {"category": category, "parts": parts, "seed": seed, "wall_s": round(wall, 1), "twin": str(out_dir),
            "metrics": res["mean"], "joints": res["joints"], "types_correct": res["types_correct"],
            "part_count_correct": res["part_count"]["correct"], "timings": rec.log["timings_s"]}


def _init_worker(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def _task(task, profile: str, out: Path) -> dict:
    label, category, parts, seed, vname, overrides = task
    try:
        r = run_one(category, parts, seed, profile, out, overrides)
        r["error"] = None
    except Exception as exc:  # noqa: BLE001 - a failed run is counted and listed, never dropped
        r = {"category": category, "parts": parts, "seed": seed, "error": repr(exc), "joints": [],
             "metrics": {"cd_s": None, "cd_m": None}, "types_correct": False, "wall_s": None}
    r["group"], r["variant"] = label, vname
    return r


def _mean(vals):
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def summarise(rows: list[dict], label_key: str) -> list[dict]:
    out = []
    for label in dict.fromkeys(r[label_key] for r in rows):
        rs = [r for r in rows if r[label_key] == label]
        joints = [j for r in rs for j in r["joints"]]
        rev = [j for j in joints if j["gt_type"] == "revolute"]
        pri = [j for j in joints if j["gt_type"] == "prismatic"]
        out.append({
            label_key: label, "runs": len(rs),
            "axis_ang": _mean([j["axis_ang"] for j in joints]),
            "axis_pos": _mean([j["axis_pos"] for j in rev]) if rev else 0.0,
            "motion_deg": _mean([j["part_motion"] for j in rev]) if rev else None,
            "motion_m": _mean([j["part_motion"] for j in pri]) if pri else None,
            "cd_s": _mean([r["metrics"]["cd_s"] for r in rs]),
            "cd_m": _mean([r["metrics"]["cd_m"] for r in rs]),
            "types_right": f"{sum(r['types_correct'] for r in rs)}/{len(rs)}",
            "wall_s": _mean([r["wall_s"] for r in rs]),
        })
    return out


def fmt(v, digits=3):
    return "–" if v is None else f"{v:.{digits}f}"


def table(summary: list[dict], label_key: str) -> str:
    head = (f"| {label_key} | runs | Axis Ang (°) | Axis Pos (×0.1 m) | Part Motion (°) | Part Motion (m) | CD-s | CD-m "
            f"| joint types right | wall time (s) |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {s[label_key]} | {s['runs']} | {fmt(s['axis_ang'])} | {fmt(s['axis_pos'])} | {fmt(s['motion_deg'])} | "
             f"{fmt(s['motion_m'], 4)} | {fmt(s['cd_s'])} | {fmt(s['cd_m'])} | {s['types_right']} | {fmt(s['wall_s'], 0)} |"
             for s in summary]
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--groups", default="acceptance", choices=sorted(GROUPS))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--out", type=Path, default=Path("bench_out/recon"))
    ap.add_argument("--jobs", type=int, default=1,
                    help="runs at once, each with cores/jobs threads (wall times then include the sharing)")
    ap.add_argument("--variant", type=parse_variant, action="append", default=None,
                    help="NAME:field=value,... config overrides; repeat to compare side by side")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    variants = ABLATIONS if args.groups == "ablation" else dict(args.variant or [("full", {})])
    started = datetime.datetime.now().isoformat(timespec="minutes")
    tasks = [(label, category, parts, seed, vname, overrides)
             for label, category, parts in GROUPS[args.groups]
             for seed in range(args.first_seed, args.first_seed + args.seeds)
             for vname, overrides in variants.items()]
    threads = max(1, (os.cpu_count() or 1) // args.jobs)
    for cat, parts, seed in dict.fromkeys((t[1], t[2], t[3]) for t in tasks):  # before the workers share them
        ensure_capture(cat, parts, seed, args.out)
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs, initializer=_init_worker, initargs=(threads,)) as pool:
        futures = [pool.submit(_task, t, args.profile, args.out) for t in tasks]
        for fut in futures:
            r = fut.result()
            rows.append(r)
            print(f"{r['group']} seed {r['seed']} {r['variant']}: {r.get('wall_s')} s, {json.dumps(r['metrics'])} "
                  f"{'ERROR ' + r['error'] if r['error'] else ''}", flush=True)
            (args.out / "results.json").write_text(json.dumps({
                "machine": machine(), "started": started, "profile": args.profile, "jobs": args.jobs,
                "threads_per_job": threads, "rows": rows}, indent=1))
    ok = [r for r in rows if not r["error"]]
    key = "variant" if args.groups == "ablation" else "group"
    if len(variants) > 1 and key == "group":  # one summary row per group and variant, side by side
        key = "group / variant"
        for r in rows:
            r[key] = f"{r['group']} / {r['variant']}"
    md = [f"Machine: {machine()}. Started {started}. Profile `{args.profile}`; captures from `twin synth` at "
          f"its defaults (128 px, 32 train views per state, consistent masks). {args.jobs} run(s) at once, "
          f"{threads} thread(s) each. Means over "
          f"{args.seeds} seed(s); failures: {len(rows) - len(ok)} of {len(rows)} runs.\n",
          table(summarise(ok, key), key)]
    md.append("\n| group | category | seed | Axis Ang | Axis Pos | Part Motion | CD-s | CD-m | types | wall (s) |\n"
              "|---|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        m = r["metrics"]
        md.append(f"| {r['group']} {r['variant'] if len(variants) > 1 else ''} | {r['category']} {r['parts']}p | "
                  f"{r['seed']} | {fmt(m.get('axis_ang'))} | {fmt(m.get('axis_pos'))} | {fmt(m.get('part_motion'), 4)} | "
                  f"{fmt(m.get('cd_s'))} | {fmt(m.get('cd_m'))} | {r['types_correct']} | {fmt(r['wall_s'], 0)} |"
                  + (f" error: {r['error']}" if r["error"] else "") + "\n")
    (args.out / "results.md").write_text("".join(md))
    print("".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
