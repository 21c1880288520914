"""Where `twin reconstruct` and `twin export` spend their time: by stage, by step, by function.

Runs the reconstruction of a capture (default: the bundled 3-part capture, `cpu` profile) and the
export of the twin it makes (all formats, CoACD, no decomposition cache: cold) under cProfile, then
prints (and writes as Markdown to --out) the stage times from `train_log.json`, the export's step
and per-part times from `export.json`, and the functions of recon/ and export/ (and the libraries they
call) with the most cumulative time.

    python benchmarks/profile_pipeline.py --out bench_out/profile [--capture DIR] [--profile cpu]
"""

from __future__ import annotations

import argparse
import cProfile
import datetime
import io
import json
import pstats
import sys
import time
from pathlib import Path


def _top(prof: cProfile.Profile, n: int, total: float) -> list[str]:
    """The ``n`` functions with the most cumulative time, as Markdown rows (share of ``total`` s)."""
    st = pstats.Stats(prof, stream=io.StringIO())
    rows = []
    for (file, line, func), (cc, nc, tt, ct, callers) in st.stats.items():
        rows.append((ct, tt, nc, f"{Path(file).parent.name}/{Path(file).name}:{line} {func}"))
    rows.sort(reverse=True)
    out = ["| function | cumulative s | share | own s | calls |", "|---|---|---|---|---|"]
    for ct, tt, nc, name in rows[:n]:
        out.append(f"| `{name}` | {ct:.1f} | {100 * ct / total:.0f} % | {tt:.1f} | {nc} |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench_out/profile"))
    ap.add_argument("--capture", type=Path, default=None)
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--top", type=int, default=30)
    args = ap.parse_args(argv)
    from export import CollisionOptions, ExportOptions
    from twin.app import pipeline
    from twin.app.bench import machine

    args.out.mkdir(parents=True, exist_ok=True)
    started = datetime.datetime.now().isoformat(timespec="minutes")
    twin_dir = args.out / "twin"
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    tw = pipeline.reconstruct(args.capture, profile=args.profile, out=twin_dir)
    prof.disable()
    t_rec = time.perf_counter() - t0
    rec_top = _top(prof, args.top, t_rec)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    res = pipeline.export(tw, twin_dir / "export", options=ExportOptions(collision=CollisionOptions(cache_dir=None)))
    prof.disable()
    t_exp = time.perf_counter() - t0
    exp_top = _top(prof, args.top, t_exp)
    log = json.loads((twin_dir / "train_log.json").read_text())
    summary = res.summary()
    md = ["# Profile of `twin reconstruct` and `twin export`\n",
          f"{machine()}; {started}; capture `{args.capture or 'assets/demo_capture'}` ({len(tw.parts)} parts), "
          f"profile `{args.profile}`; export of that twin, all formats, CoACD, cold (no cache). Under cProfile "
          f"(which adds a few per cent). Command: `python benchmarks/profile_pipeline.py --out {args.out}`.\n",
          f"## `twin reconstruct`: {t_rec:.1f} s\n", "| stage | s | share |", "|---|---|---|"]
    stages = log["timings_s"]
    md += [f"| {k} | {v:.1f} | {100 * v / t_rec:.0f} % |" for k, v in stages.items()]
    md += [f"| other (loading, labels, views, saving) | {t_rec - sum(stages.values()):.1f} | "
           f"{100 * (t_rec - sum(stages.values())) / t_rec:.0f} % |", "", "Functions by cumulative time:", ""] + rec_top
    md += ["", f"## `twin export`: {t_exp:.1f} s\n", "| step | s | share |", "|---|---|---|"]
    md += [f"| {k} | {v:.1f} | {100 * v / t_exp:.0f} % |" for k, v in summary["timings_s"].items()]
    md += ["", "| part | convex pieces | decomposition s |", "|---|---|---|"]
    md += [f"| {p['name']} | {p['convex_pieces']} | {p['decomposition_s']:.1f} |" for p in summary["parts"]]
    md += ["", "Functions by cumulative time (the CoACD runs themselves are in worker processes, so they show "
           "here as the time the export waits on them):", ""] + exp_top
    text = "\n".join(md) + "\n"
    (args.out / "profile.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
