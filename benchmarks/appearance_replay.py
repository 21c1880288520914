"""Appearance of reconstructed twins: the capture replayed through the exported MJCF.

For each capture (the bundled demo capture and `twin synth` objects whose seeds no appearance
work was tuned on) it reconstructs through the one pipeline (labels auto, the given profile),
(a twin already in --out is reused) and exports twice with an empty CoACD cache each time -- textures off, then on -- and renders the
MJCF of each at the capture's test cameras in both states (`sim_tests.render.replay`, what
`twin validate --capture` checks): median depth error, silhouette IoU, colour PSNR. It also
replays the ground-truth twin's export (flat part colours) as the reference row.

    python benchmarks/appearance_replay.py --out bench_out/appearance [--profile cpu]

Writes results.json and prints the markdown table of docs/appearance.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import tempfile
import time
from pathlib import Path

# (name, None = the bundled capture | (category, parts, seed)); seed 62 is held out.
CAPTURES = [("demo", None), ("storage4_s62", ("storage", 4, 62))]


def _replay_row(xml: Path, cap: Path, states: dict) -> dict:
    from sim_tests.render import replay

    return {r.state: {"depth_mm": round(1000 * r.depth_median, 2), "iou": round(r.iou, 4), "psnr_db": round(r.psnr, 2)}
            for r in replay(xml, cap, states)}


def _timed_export(pipeline, tw, out: Path, textures: bool) -> tuple[Path, float]:
    from export import CollisionOptions, ExportOptions

    with tempfile.TemporaryDirectory(prefix="twin-bench-cache-") as cache:
        t0 = time.perf_counter()
        res = pipeline.export(tw, out, options=ExportOptions(textures=textures,
                                                             collision=CollisionOptions(cache_dir=Path(cache))))
        return res.files["mjcf"], time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench_out/appearance"))
    ap.add_argument("--profile", default="cpu")
    args = ap.parse_args(argv)
    from common import ensure_capture
    from twin.app import pipeline
    from twin.app.bench import machine
    from twin.model import Twin

    args.out.mkdir(parents=True, exist_ok=True)
    started = datetime.datetime.now().isoformat(timespec="minutes")
    rows = []
    for name, synth in CAPTURES:
        cap = pipeline.BUNDLED_CAPTURE if synth is None else ensure_capture(*synth, args.out / f"capture_{name}")
        twin_dir = args.out / f"twin_{name}"
        t0 = time.perf_counter()
        if (twin_dir / "twin.json").exists():  # a rerun into the same --out keeps the reconstructions
            tw, secs = Twin.load(twin_dir), None
        else:
            tw = pipeline.reconstruct(cap, profile=args.profile, out=twin_dir)
            secs = round(time.perf_counter() - t0, 1)
        row = {"object": name, "reconstruct_s": secs}
        states = {s: tw.state_config(s) for s in tw.observed_states}
        flat_xml, row["export_flat_s"] = _timed_export(pipeline, tw, args.out / f"export_flat_{name}", False)
        xml, row["export_textured_s"] = _timed_export(pipeline, tw, args.out / f"export_{name}", True)
        row["reconstructed_flat"] = _replay_row(flat_xml, cap, states)
        row["reconstructed"] = _replay_row(xml, cap, states)
        gt = Twin.load(Path(cap) / "gt" / "twin")
        gt_res = pipeline.export(gt, args.out / f"export_gt_{name}", formats="mjcf")
        row["ground_truth"] = _replay_row(gt_res.files["mjcf"], cap, {s: gt.state_config(s) for s in ("start", "end")})
        rows.append(row)
        print(json.dumps(row), flush=True)
    (args.out / "results.json").write_text(json.dumps({"machine": machine(), "started": started, "rows": rows}, indent=2))
    print(f"\nMachine: {machine()}. Started {started}. `python benchmarks/appearance_replay.py --profile {args.profile}`\n")
    print("| object | export | state | depth median (mm) | silhouette IoU | colour PSNR (dB) | export (s, cold) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        for key, label, secs in (("reconstructed", "reconstruction, textured", r["export_textured_s"]),
                                 ("reconstructed_flat", "reconstruction, flat colours", r["export_flat_s"]),
                                 ("ground_truth", "ground-truth twin (flat colours)", None)):
            for s, m in r[key].items():
                print(f"| {r['object']} | {label} | {s} | {m['depth_mm']} | {m['iou']} | {m['psnr_db']} | "
                      f"{'' if secs is None else round(secs, 1)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
