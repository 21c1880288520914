"""A synthetic capture through nerfstudio recordings and back: do the joints stay the same?

Renders a `twin synth` capture, writes each state's training views as a nerfstudio recording
(`twin.importers.nerfstudio.write_recording`), reads both back with `twin import`, reconstructs the
original and the imported capture with the same seed and compares their joints (axis direction and
the two states' joint values) and their scores against the ground truth.

    python benchmarks/import_roundtrip.py --out bench_out/import_roundtrip [--object storage:3:140]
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
import common  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_out/import_roundtrip"))
    ap.add_argument("--object", default="storage:3:140", help="category:parts:seed")
    a = ap.parse_args()
    from recon.evaluate import evaluate
    from twin.app import pipeline
    from twin.capture import load_capture
    from twin.importers.nerfstudio import import_recordings, write_recording

    cat, parts, seed = a.object.split(":")
    orig = common.ensure_capture(cat, int(parts), int(seed), a.out / "original")
    cap = load_capture(orig, splits=("train",))
    for s in ("start", "end"):
        (a.out / f"nerfstudio_{s}").mkdir(parents=True, exist_ok=True)
        write_recording(cap.train(s), a.out / f"nerfstudio_{s}")
    import_recordings(a.out / "nerfstudio_start", a.out / "nerfstudio_end", a.out / "imported")
    print(f"# {platform.node()} {platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}, {a.object}", flush=True)
    joints, scores = {}, {}
    for name in ("original", "imported"):
        c = pipeline.load_capture(a.out / name)
        rec = pipeline.run_reconstruction(c, pipeline.find_labels(c, "capture"), pipeline.recon_config("cpu"), seed=0)
        joints[name] = {j.name: (np.asarray(j.axis), j.states, j.type) for j in rec.twin.movable_joints}
        scores[name] = evaluate(rec.twin, orig)["mean"]
    print("| joint | axis direction apart (deg) | joint values apart, start / end (deg or mm) |\n|---|---|---|")
    for name, (ax, st, kind) in joints["original"].items():
        ax2, st2, _ = joints["imported"][name]
        apart = np.degrees(np.arccos(min(1.0, abs(float(ax @ ax2)))))
        d = [abs(st[s] - st2[s]) * (180 / np.pi if kind == "revolute" else 1000.0) for s in ("start", "end")]
        print(f"| {name} ({kind}) | {apart:.4f} | " + " / ".join(f"{v:.4f}" for v in d) + " |")
    print("\nagainst the ground truth:", json.dumps({k: {m: round(v, 4) for m, v in s.items() if v is not None}
                                                      for k, s in scores.items()}))


if __name__ == "__main__":
    main()
