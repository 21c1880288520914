"""A synthetic capture through each recording format and back: do the joints stay the same?

Renders a `twin synth` capture, writes each state's training views as a recording of each format
(nerfstudio, Polycam, Record3D: each reader module's `write_recording`), reads both back with the
format's `twin import` reader, reconstructs the original and every imported capture with the same
seed and the same label source (default: mask-free discovery, as the formats carry no part labels) and compares their joints (axis direction and the two states' joint values) and their scores
against the ground truth. Polycam and Record3D carry no masks: they go through the crop (the
synthetic capture has depth on the object only, so it should keep it whole), their colour through
JPEG, and they are imported as two recordings in separate frames, so the end state goes through the
registration to the start state (recon/recordings.py) before the reconstruction.

    python benchmarks/import_roundtrip.py --out bench_out/import_roundtrip [--object storage:3:140]
        [--formats nerfstudio,polycam,record3d]
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]
import common  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_out/import_roundtrip"))
    ap.add_argument("--object", default="storage:3:140", help="category:parts:seed")
    ap.add_argument("--formats", default="nerfstudio,polycam,record3d")
    ap.add_argument("--labels", default="motion", help="label source for every reconstruction: the recordings of "
                    "Polycam and Record3D carry no part labels, so the original is reconstructed without its own too")
    a = ap.parse_args()
    from recon.evaluate import evaluate
    from twin.app import pipeline
    from twin.capture import load_capture

    cat, parts, seed = a.object.split(":")
    orig = common.ensure_capture(cat, int(parts), int(seed), a.out / "original")
    cap = load_capture(orig, splits=("train",))
    formats = a.formats.split(",")
    for fmt in formats:
        mod = importlib.import_module(f"twin.importers.{fmt}")
        rec = {}
        for s in ("start", "end"):
            rec[s] = a.out / f"{fmt}_{s}" if fmt != "record3d" else a.out / f"{fmt}_{s}.r3d"
            if fmt != "record3d":
                rec[s].mkdir(parents=True, exist_ok=True)
            mod.write_recording(cap.train(s), rec[s])
        mod.import_recordings(rec["start"], rec["end"], a.out / f"imported_{fmt}")
    print(f"# {platform.node()} {platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}, {a.object}", flush=True)
    joints, scores = {}, {}
    for name in ["original"] + [f"imported_{f}" for f in formats]:
        cfg = pipeline.recon_config("cpu")
        c = pipeline.prepare_capture(pipeline.load_capture(a.out / name), cfg, 0)  # Polycam / Record3D: two recordings
        rec = pipeline.run_reconstruction(c, pipeline.find_labels(c, a.labels), cfg, seed=0)
        joints[name] = {j.name: (np.asarray(j.axis), j.states, j.type) for j in rec.twin.movable_joints}
        scores[name] = evaluate(rec.twin, orig)["mean"]
        between = c.meta.get("pose_registration", {}).get("between_recordings")
        if between:
            print(name, "end recording registered:", json.dumps({k: round(v, 5) for k, v in between.items()
                                                                 if isinstance(v, float)}), flush=True)
        print(name, rec.twin.provenance.get("part_labels"), json.dumps({m: round(v, 4) for m, v in scores[name].items()
                                                                      if v is not None}), flush=True)
    print("| format | joint | axis direction apart (deg) | joint values apart, start / end (deg or mm) |\n|---|---|---|---|")
    for fmt in formats:
        for name, (ax, st, kind) in joints["original"].items():
            ax2, st2, _ = joints[f"imported_{fmt}"].get(name, (np.full(3, np.nan), {"start": np.nan, "end": np.nan}, kind))
            apart = np.degrees(np.arccos(min(1.0, abs(float(ax @ ax2)))))
            d = [abs(st[s] - st2[s]) * (180 / np.pi if kind == "revolute" else 1000.0) for s in ("start", "end")]
            print(f"| {fmt} | {name} ({kind}) | {apart:.4f} | " + " / ".join(f"{v:.4f}" for v in d) + " |")


if __name__ == "__main__":
    main()
