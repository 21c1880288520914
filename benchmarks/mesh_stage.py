"""Time and accuracy of the part meshes alone, for mesh settings side by side.

The meshes depend on the captured depth and the final part motions, which the registrations fix
(the motion initialisation and the final motion refinement), not on how long the Gaussians trained:
so each run trains a 60-step schedule and measures the mesh stage (``train_log.json`` ``meshes``),
each part mesh (triangles, closed or not) and the twin's Chamfer distances against the ground truth.

    python benchmarks/mesh_stage.py --captures bench_out/fridge3_s202,assets/demo_capture \\
        --variant before:mesh_flat_tolerance=0 --variant now: [--rounds 1]

Each ``--variant NAME:field=value,...`` is a set of :class:`recon.config.ReconConfig` overrides on top
of the short schedule; variants take turns per capture. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import sys
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]

import common  # noqa: E402

SHORT = dict(warmup_steps=30, soft_steps=20, hard_steps=10, densify_until=20)


def run(capture: Path, overrides: dict) -> dict:
    """One reconstruction with the short schedule and ``overrides``; mesh stage seconds, meshes and CDs."""
    from recon.config import ReconConfig
    from recon.evaluate import evaluate
    from recon.pipeline import reconstruct
    from twin.capture import load_capture

    cfg = ReconConfig().with_(**{**SHORT, **overrides})
    t0 = time.perf_counter()
    rec = reconstruct(load_capture(capture), cfg=cfg)
    seconds = time.perf_counter() - t0
    scores = evaluate(rec.twin, capture)
    parts = [(len(p.trimesh.faces), bool(p.trimesh.is_watertight)) for p in rec.twin.parts]
    return {"meshes_s": rec.log["timings_s"]["meshes"], "total_s": seconds, "parts": parts,
            "cd_s": scores["mean"]["cd_s"], "cd_m": scores["mean"]["cd_m"], "cd_w": scores["mean"]["cd_w"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--captures", default="assets/demo_capture", help="comma-separated capture folders with gt/")
    ap.add_argument("--variant", action="append", default=[], help="NAME:field=value,... (ReconConfig overrides)")
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    variants = [(v.partition(":")[0], common.config_overrides(v.partition(":")[2])) for v in args.variant or ["now:"]]
    print(f"{platform.node()} ({platform.processor() or platform.machine()}); "
          f"{datetime.datetime.now().isoformat(timespec='minutes')}; the short schedule {SHORT}", flush=True)
    rows = []
    for cap in map(Path, args.captures.split(",")):
        for r in range(args.rounds):
            for name, over in variants:
                res = run(cap, over)
                print(f"  {cap.name} / {name} / round {r}: meshes {res['meshes_s']:.1f} s, parts {res['parts']}", flush=True)
                rows.append((cap.name, name, res))
    print("\n| capture | variant | mesh stage (s) | part triangles (closed) | CD-s | CD-m | CD-w |\n|---|---|---|---|---|---|---|")
    for cap, name, res in rows:
        parts = ", ".join(f"{n:,}{'' if closed else ' (open)'}" for n, closed in res["parts"])
        print(f"| {cap} | {name} | {res['meshes_s']:.1f} | {parts} | {res['cd_s']:.3f} | {res['cd_m']:.3f} | {res['cd_w']:.3f} |")


if __name__ == "__main__":
    main()
