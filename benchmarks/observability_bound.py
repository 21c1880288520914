"""How much of each part a capture ever shows, and the Chamfer distance of a perfect reconstruction
of exactly what was seen -- a floor under CD-m for any method without a shape prior.

For every part of the ground-truth twin: sample 10,000 points on its canonical mesh (the metric's
sampling), pose them at each observed state, and call a point observed when some training view of
that state sees it (it projects inside the image and the rendered depth there is within 3 mm of
the point's depth). The "oracle" reconstruction is the observed points only; its CD against all
samples (both directions, squared, x1000, the FORMATS.md metric) is what even a flawless
reconstruction of the visible surface scores. Doors are seen almost whole; drawers only 40-70%
(their trays stay partly inside the cabinet), yet the unseen parts lie close to seen ones, so the
oracle CD stays small -- a method's CD-m far above it is the method's, not the capture's.

    python benchmarks/observability_bound.py --out docs/observability.md
    python benchmarks/observability_bound.py --objects storage:10 storage:20 --seeds 1 --out docs/observability_large.md
"""

from __future__ import annotations

import argparse
import datetime
import sys
import tempfile
from pathlib import Path

import numpy as np

OBJECTS = [("microwave", 2), ("table", 2), ("storage", 3), ("storage", 5), ("fridge", 3), ("laptop", 2)]
DEPTH_TOL = 0.003  # m


def observed_fraction(twin, capture, part, n: int = 10000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n,3) canonical samples on ``part`` and (n,) bool: seen in some training view of either state."""
    from recon.metrics import sample_surface

    pts = sample_surface(twin.mesh(part), n, seed)
    seen = np.zeros(len(pts), bool)
    for state in ("start", "end"):
        pose = twin.part_poses(twin.state_config(state))[part.name]
        world = pts @ pose[:3, :3].T + pose[:3, 3]
        for v in capture.train(state):
            uv, z = v.camera.project(world)
            h, w = v.depth.shape
            c, r = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
            inside = (z > 0) & (c >= 0) & (c < w) & (r >= 0) & (r < h)
            d = np.zeros(len(pts))
            d[inside] = v.depth[r[inside], c[inside]]
            seen |= inside & (d > 0) & (np.abs(d - z) < DEPTH_TOL)
    return pts, seen


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("docs/observability.md"))
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--objects", nargs="+", default=None, help="category:parts (default: the 2-5 part set)")
    args = ap.parse_args(argv)
    objects = [(o.split(":")[0], int(o.split(":")[1])) for o in args.objects] if args.objects else OBJECTS
    from recon.metrics import chamfer_points
    from twin.app.bench import machine
    from twin.capture import load_capture
    from twin.model import Twin
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    lines = ["# What the capture shows: a floor under CD-m\n",
             f"{machine()}, {datetime.date.today()}; `python benchmarks/observability_bound.py`; `twin synth` "
             "defaults (128 px, 32 training views per state). For each moving part: the share of its surface seen "
             "by at least one training view in either state, and the CD (x1000, both directions, squared) of an "
             "oracle that reconstructs exactly the seen surface and nothing else.\n",
             "| object | seed | part | kind | surface seen | oracle CD |", "|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for cat, n in objects:
            for seed in range(args.seeds):
                d = Path(tmp) / f"{cat}{n}_{seed}"
                synthesize(make_object(cat, n, seed), d, SynthOptions(seed=seed, test_views=0))
                twin, cap = Twin.load(d / "gt" / "twin"), load_capture(d, splits=("train",))
                for j in twin.joints:
                    part = twin.part(j.child)
                    pts, seen = observed_fraction(twin, cap, part)
                    cd = chamfer_points(pts[seen], pts) * 1000 if seen.any() else float("inf")
                    lines.append(f"| {cat} {n}p | {seed} | {part.name} | {j.type} | {100 * seen.mean():.1f}% | {cd:.3f} |")
                    print(lines[-1], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
