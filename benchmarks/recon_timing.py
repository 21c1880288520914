"""Wall time of `twin reconstruct` for this tree against a git revision, side by side on one machine.

This VM's speed varies by a third between hours, so a timing is only comparable with one taken in
the same session: this script checks the revision out into a temporary git worktree, and runs
`python -m twin reconstruct CAPTURE` from each tree in turns (this tree, the revision, this tree, ...;
the same virtual environment), one at a time with both cores, then scores each twin with `twin eval`
when the capture has ground truth.

    python benchmarks/recon_timing.py --against REV [--captures assets/demo_capture,...] [--rounds 2]
        [--out bench_out/recon_timing]

Prints a Markdown table of wall time (the command's), its stages (train_log.json ``timings_s``) and the
mean Axis Ang / Axis Pos per tree, and writes ``results.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_tree(tree: Path, capture: Path, out: Path) -> dict:
    """One `twin reconstruct` (and `twin eval` where ``capture/gt`` exists) from ``tree``'s sources."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "twin", "reconstruct", str(capture), "--out", str(out)], cwd=tree,
                   check=True, stdout=subprocess.DEVNULL)
    row = {"wall_s": time.perf_counter() - t0,
           "stages_s": json.loads((out / "train_log.json").read_text())["timings_s"]}
    if (capture / "gt").is_dir():
        res = subprocess.run([sys.executable, "-m", "twin", "eval", str(out), "--gt", str(capture), "--json", "-"], cwd=tree,
                             check=True, capture_output=True, text=True)
        mean = json.loads(res.stdout)["mean"]
        row.update(axis_ang=mean["axis_ang"], axis_pos_mm=100 * mean["axis_pos"])
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", required=True, metavar="REV", help="git revision to compare with")
    ap.add_argument("--captures", default="assets/demo_capture", help="comma-separated capture folders")
    ap.add_argument("--rounds", type=int, default=2, help="runs per tree and capture (taking turns)")
    ap.add_argument("--out", type=Path, default=Path("bench_out/recon_timing"))
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from twin.app.bench import machine

    args.out.mkdir(parents=True, exist_ok=True)
    started = datetime.datetime.now().isoformat(timespec="minutes")
    captures = [Path(c).resolve() for c in args.captures.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="twin_rev_") as tmp:
        old = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.against], check=True,
                       capture_output=True)
        try:
            for cap in captures:
                for r in range(args.rounds):
                    for label, tree in (("this tree", ROOT), (args.against, old)):
                        row = run_tree(tree, cap, Path(tmp) / "twin")
                        row.update(capture=cap.name, tree=label, round=r)
                        rows.append(row)
                        print(f"{cap.name} / {label} / round {r}: {row['wall_s']:.1f} s", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False,
                           capture_output=True)
    (args.out / "results.json").write_text(json.dumps({"machine": machine(), "started": started, "rows": rows},
                                                      indent=1) + "\n")
    print(table(rows, machine(), started))
    return 0


def table(rows: list[dict], machine: str, started: str) -> str:
    """Markdown: per capture and tree, the median wall time and stages over the rounds, and the accuracy."""
    stages = sorted({k for r in rows for k in r["stages_s"]}, key=list(rows[0]["stages_s"]).index)
    lines = [f"{machine}; started {started}; `python -m twin reconstruct CAPTURE` (cpu profile, both cores), "
             "medians over the rounds, trees taking turns", "",
             "| capture | tree | runs | wall (s) | " + " | ".join(stages) + " | Axis Ang (deg) | Axis Pos (mm) |",
             "|---|---|---|---|" + "---|" * len(stages) + "---|---|"]
    for key in dict.fromkeys((r["capture"], r["tree"]) for r in rows):
        sel = [r for r in rows if (r["capture"], r["tree"]) == key]
        med = lambda f: statistics.median(f(r) for r in sel)
        acc = (f"{med(lambda r: r['axis_ang']):.3f} | {med(lambda r: r['axis_pos_mm']):.1f}" if "axis_ang" in sel[0]
               else "– | –")
        lines.append(f"| {key[0]} | {key[1]} | {len(sel)} | {med(lambda r: r['wall_s']):.1f} | "
                     + " | ".join(f"{med(lambda r: r['stages_s'].get(s, 0.0)):.1f}" for s in stages) + f" | {acc} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
