"""Object-from-scene crop (twin/importers/crop.py): mask IoU against the renderer's silhouette.

Renders `twin synth --scene` views (a floor and a box beside the object) of each object, hands them to
the crop as a recording without masks shows them (every depth pixel kept), and prints the median and
worst per-view IoU of the crop's masks against the true silhouettes, for each noise setting.

    python benchmarks/crop_accuracy.py [--objects storage:3:103,table:4:104,oven:2:105,fridge:3:106] [--views 24]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]

SETTINGS = {
    "object only (no scene)": {"scene": False},
    "scene, noise-free": {"scene": True},
    "scene, 2 mm at 1 m + 5 % holes + flying pixels": {"scene": True, "depth_noise_mm": 2.0, "depth_holes": 0.05,
                                                      "flying_pixels": 0.5},
}


def main() -> None:
    from twin.capture import View
    from twin.importers.crop import crop_views
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, render_capture

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="storage:3:103,table:4:104,oven:2:105,fridge:3:106")
    ap.add_argument("--views", type=int, default=24)
    a = ap.parse_args()
    print(f"# {platform.node()} {platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}\n")
    print("| object | setting | median IoU | worst view | support plane found | s |\n|---|---|---|---|---|---|")
    for spec in a.objects.split(","):
        cat, parts, seed = spec.split(":")
        twin = make_object(cat, int(parts), int(seed))
        for name, kw in SETTINGS.items():
            cap = render_capture(twin, SynthOptions(views=a.views, test_views=0, seed=int(seed), **kw))
            truth = cap.train("start")
            raw = [View(v.name, v.state, v.split, v.camera, v.rgb, (v.depth > 0).astype(np.float32), v.depth) for v in truth]
            t0 = time.perf_counter()
            out, rep = crop_views(raw)
            dt = time.perf_counter() - t0
            ious = [((o.alpha >= 0.5) & t.mask).sum() / max(1, ((o.alpha >= 0.5) | t.mask).sum()) for o, t in zip(out, truth)]
            print(f"| {spec} | {name} | {np.median(ious):.3f} | {min(ious):.3f} | {'yes' if rep.plane is not None else 'no'} | "
                  f"{dt:.1f} |", flush=True)


if __name__ == "__main__":
    main()
