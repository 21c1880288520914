"""Initial part motions on the held-out pool: mirror solutions with and without the mirror test.

For every object of :func:`heldout.report_pool` (seeds >= 100, every category, half one colour,
oblique doors), renders a `twin synth` capture (128 px, 32 views per state, capture labels -- the
generator's *perfect* labels -- noise-free depth, exact poses), runs the motion initialisation
(:func:`recon.pipeline.initial_motions`, canonical state ``start``) twice on the same capture --
with the mirror test (the default :class:`recon.motion_init.TieBreak`) and without it (no half
turns tried, no match or attachment test; the truncated-cost ranking and the free-space test on the
multi-start's own candidates stay) -- and compares each
moving part's motion with the ground truth: rotation error (deg), the part's points moved wrong by
(mean, mm), and a *mirror* when the rotation is more than 90 degrees off.

This is the initial motion, before training: training and the final registration polish a right
start (see docs/reconstruction.md); they do not leave a wrong one.

    python benchmarks/motion_init_heldout.py --out bench_out/motion_init [--n 60] [--oblique 6] [--start 100]

Writes ``results.jsonl`` (a row per object and variant, appended as each finishes) and prints a
Markdown summary and the per-object table.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]
import heldout  # noqa: E402

VARIANTS = ("mirror test", "without")


def motion_errors(cap_dir: Path, tie_overrides: dict) -> dict:
    """Initial motions of the capture's parts against the ground truth (see the module docs)."""
    import torch

    from recon.config import ReconConfig
    from recon.pipeline import _extent, initial_motions, labels_from_capture, training_views
    from twin.capture import load_capture
    from twin.geometry import geodesic_angle
    from twin.model import Twin

    cfg = ReconConfig(**tie_overrides)
    cap = load_capture(cap_dir)
    labels = labels_from_capture(cap)
    views = training_views(cap, labels, cfg.max_resolution, torch.device("cpu"))
    extent, _ = _extent(views)
    t0 = time.perf_counter()
    motions, static, _, _ = initial_motions(views, labels, cfg, "start", "end", extent, np.random.default_rng(0), [])
    seconds = time.perf_counter() - t0
    gt = Twin.load(cap_dir / "gt" / "twin")
    truth = heldout.true_motions(gt)
    moving = set(truth)
    parts = []
    for p in gt.parts:
        if p.name not in moving:
            continue
        M, x = truth[p.name]
        mo = motions[p.label]
        wrong = np.linalg.norm(x @ mo.R.T + mo.T - (x @ M[:3, :3].T + M[:3, 3]), axis=1).mean()
        rot = float(np.degrees(geodesic_angle(mo.R, M[:3, :3])))
        parts.append({"part": p.name, "true_deg": float(np.degrees(geodesic_angle(M[:3, :3], np.eye(3)))),
                      "rotation_error_deg": round(rot, 3), "moved_wrong_mm": round(1000 * float(wrong), 2),
                      "mirror": rot > 90.0})
    return {"parts": parts, "static_right": gt.parts[static].name not in moving, "seconds": round(seconds, 1)}


def summary(rows: list[dict]) -> str:
    lines = ["| variant | objects | parts | mirror parts | objects with a mirror | all parts <= 0.5 deg / 5 mm | "
             "median rotation error (deg) | static part right |", "|---|---|---|---|---|---|---|---|"]
    for v in VARIANTS:
        rs = [r for r in rows if r["variant"] == v and "error" not in r]
        parts = [p for r in rs for p in r["parts"]]
        if not rs:
            continue
        good = sum(all(p["rotation_error_deg"] <= 0.5 and p["moved_wrong_mm"] <= 5 for p in r["parts"]) for r in rs)
        lines.append(f"| {v} | {len(rs)} | {len(parts)} | {sum(p['mirror'] for p in parts)} | "
                     f"{sum(any(p['mirror'] for p in r['parts']) for r in rs)} | {good} | "
                     f"{np.median([p['rotation_error_deg'] for p in parts]):.3f} | {sum(r['static_right'] for r in rs)} |")
    return "\n".join(lines)


def per_object(rows: list[dict]) -> str:
    lines = ["| object | one colour | variant | worst rotation error (deg) | worst moved wrong (mm) | mirrors |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['object']} | {r['one_colour']} | {r['variant']} | failed: {r['error']} | | |")
            continue
        ps = r["parts"]
        lines.append(f"| {r['object']} | {'yes' if r['one_colour'] else 'no'} | {r['variant']} | "
                     f"{max(p['rotation_error_deg'] for p in ps):.2f} | {max(p['moved_wrong_mm'] for p in ps):.1f} | "
                     f"{sum(p['mirror'] for p in ps)} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_out/motion_init"))
    ap.add_argument("--n", type=int, default=60, help="procedural objects of the pool")
    ap.add_argument("--oblique", type=int, default=6, help="oblique doors of the pool")
    ap.add_argument("--start", type=int, default=heldout.REPORT_SEED_START, help="first seed of the pool (>= 100)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    pool = heldout.report_pool(a.n, a.oblique, a.start)
    assert not heldout.tuning_check(pool)
    print(f"# {platform.node()} {platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}, {len(pool)} held-out objects",
          flush=True)
    rows = []
    for item in pool:
        cap = heldout.synthesize_item(item, a.out / "captures" / item.name, a.out)
        for v in VARIANTS:
            overrides = {} if v == "mirror test" else {"tie_mirrors": False, "tie_match_margin": 10**9,
                                                        "tie_attach_margin": float("inf")}
            row = {"object": item.name, "one_colour": item.one_colour, "variant": v}
            try:
                row.update(motion_errors(cap, overrides))
            except Exception as exc:  # noqa: BLE001 - a failure is a result of the benchmark
                row["error"] = f"{type(exc).__name__}: {exc}"
            rows.append(row)
            with open(a.out / "results.jsonl", "a") as f:
                f.write(json.dumps(row, default=float) + "\n")
            print(json.dumps(row, default=float), flush=True)
    print(summary(rows))
    print()
    print(per_object(rows))


if __name__ == "__main__":
    main()
