"""`twin validate` wall time on exported `twin synth` objects up to 20 parts, and the fault count.

Each object's ground-truth twin is exported (all three formats, fast CoACD settings -- the export
is not what is timed here), then `sim_tests.validate` runs on the export folder with the twin and
the capture, exactly as `twin validate EXPORT --twin TWIN --capture CAPTURE` does: MuJoCo (MJCF and
URDF), PyBullet, yourdfpy, usd-core and newton, every check. Timed per object, with the time
each simulator took.

    python benchmarks/validate_timing.py --out bench_out/validate
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

OBJECTS = [("microwave", 2), ("storage", 5), ("storage", 10), ("storage", 20)]



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench_out/validate"))
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    from export import CollisionOptions, ExportOptions
    from twin.app import pipeline
    from twin.app.bench import machine
    from common import ensure_capture

    args.out.mkdir(parents=True, exist_ok=True)
    started = datetime.datetime.now().isoformat(timespec="minutes")
    rows = []
    for category, parts in OBJECTS:
        cap = ensure_capture(category, parts, 0, args.out / f"{category}_{parts}p", views=8, test_views=0)
        exp = cap / "export"
        if not (exp / "export.json").exists():
            pipeline.export(cap / "gt" / "twin", exp, options=ExportOptions(collision=CollisionOptions.fast(
                cache_dir=args.out / "cache")))
        walls, report = [], None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            report = pipeline.validate(exp, twin=cap / "gt" / "twin", capture=cap)
            walls.append(time.perf_counter() - t0)
        row = {"object": f"{category} {parts}p", "parts": parts, "ok": report.ok, "checks": len(report.checks),
               "failures": [f"{c.check} ({c.simulator})" for c in report.failures],
               "best_s": round(min(walls), 2), "walls_s": [round(w, 2) for w in walls]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    (args.out / "results.json").write_text(json.dumps({"machine": machine(), "started": started, "rows": rows}, indent=1))
    md = [f"Machine: {machine()}. Started {started}. `python benchmarks/validate_timing.py`: `twin validate` on the "
          f"export folder (URDF, MJCF, USD) of each ground-truth twin, with `--twin` and `--capture`; best of "
          f"{args.repeats}.\n\n| object | checks run | all passed | wall time (s) |\n|---|---|---|---|\n"]
    md += [f"| {r['object']} | {r['checks']} | {r['ok']} | {r['best_s']:.1f} |\n" for r in rows]
    (args.out / "results.md").write_text("".join(md))
    print("".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
