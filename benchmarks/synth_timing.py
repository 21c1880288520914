"""Time `twin synth` for every category at its default size (the foundation issue's acceptance).

    python benchmarks/synth_timing.py [--out docs/synth_timing.md]

Each category is generated and rendered at the CPU defaults (128 px, 32 + 8 views per state,
consistent masks) into a temporary folder, three times; the median wall time is reported.
"""

from __future__ import annotations

import argparse
import datetime
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("docs/synth_timing.md"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    from twin.app.bench import machine
    from twin.synth.categories import CATEGORIES
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cat, (_, allowed, default) in CATEGORIES.items():
            for n in sorted({default, allowed[-1]}):
                times = []
                for r in range(args.repeats):
                    t0 = time.perf_counter()
                    synthesize(make_object(cat, n, seed=r), Path(tmp) / f"{cat}_{n}_{r}", SynthOptions(seed=r))
                    times.append(time.perf_counter() - t0)
                rows.append((cat, n, statistics.median(times)))
                print(f"{cat:10s} {n:2d} parts: {rows[-1][2]:.2f} s", flush=True)
    md = [f"# `twin synth` wall time per category\n",
          f"{machine()}, {datetime.date.today()}; defaults (128 px, 32 train + 8 test views per state, consistent "
          f"masks); median of {args.repeats} seeds; includes writing the capture, gt/ meshes, gt/twin and gt/urdf.\n",
          "| category | parts | seconds |", "|---|---|---|"]
    md += [f"| {c} | {n} | {t:.2f} |" for c, n, t in rows]
    md.append(f"\nSlowest: {max(r[2] for r in rows):.2f} s; mean {statistics.mean(r[2] for r in rows):.2f} s.\n")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
