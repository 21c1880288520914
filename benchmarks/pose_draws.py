"""How camera pose error reaches the joints' axes, over many draws of the error: the depth alone.

A `twin synth` capture is rendered once with exact cameras; each draw writes new camera errors onto
its poses (0.5 deg / 5 mm per view, i.i.d. or drifting, as `twin synth --pose-noise-deg/--pose-noise-mm
[--pose-drift]` does). For each draw, every moving part's motion is measured between the two states'
fused depth of the part as the final motion refinement does (recon/refine.py: a drawer's forward and
backward translation fits, a door's rigid ICP; coarse to fine, from the true motion, so the
figure is what the depth says, not how far a search wanders), from the capture's perfect part labels, at

* ``given``: the poses as written;
* ``onto``: every end view registered, on the static part, to the start state's static depth
  (recon.poses.register_to_reference, as reconstruction does after training);
* ``within``: each state's views registered to each other (recon.poses.register_capture);
* ``within+onto``: both.

No training: this isolates the geometry, so dozens of draws take minutes where a reconstruction per
draw would take hours. Error: angle (deg) between the measured axis and the true one.

    python benchmarks/pose_draws.py --objects storage:3:31,storage:3:101 --draws 8 [--drift] [--set field=value,...]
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


def perturbed(capture, opts, rng, centre):
    """The capture with new errors on its training poses (the synth's own noise model)."""
    from recon.poses import corrected
    from twin.capture import Capture
    from twin.synth.synthesize import _moved, _perturbed, drift_round

    views = {s: dict(capture.views[s]) for s in capture.views}
    for s in ("start", "end"):
        train = capture.train(s)
        if opts.pose_drift:
            errs = drift_round([v.camera for v in train], centre, opts, rng)
            cams = [_moved(v.camera, R, t) for v, (R, t) in zip(train, errs)]
        else:
            cams = [_perturbed(v.camera, opts, rng) for v in train]
        views[s]["train"] = [corrected(v, c.c2w @ np.linalg.inv(v.camera.c2w)) for v, c in zip(train, cams)]
    return Capture(views=views, root=capture.root, meta=capture.meta)


def onto_canonical(capture, cfg, static: int):
    """Every end view registered on its static pixels to the start views' static depth."""
    from recon.poses import corrected, register_to_reference, registration_view
    from twin.capture import Capture

    rng = np.random.default_rng(0)
    dv = lambda v: registration_view(v, cfg, rng, keep=v.labels == static)  # noqa: E731
    C, _ = register_to_reference([dv(v) for v in capture.train("end")], [dv(v) for v in capture.train("start")], cfg)
    views = {s: dict(capture.views[s]) for s in capture.views}
    views["end"]["train"] = [corrected(v, c) for v, c in zip(capture.train("end"), C)]
    return Capture(views=views, root=capture.root, meta=capture.meta)


def _truth_of(c: dict, gt: list[dict]) -> dict:
    """The true joint whose motion carries the part's start points (N,3) onto its end points best."""
    from scipy.spatial import cKDTree

    tree = cKDTree(c["end"])
    moved = lambda T: c["start"] @ T[:3, :3].T + T[:3, 3]  # noqa: E731
    return min(gt, key=lambda g: float(np.median(tree.query(moved(g["motion"]))[0])))


def joint_errors(capture, gt: list[dict], static: int, voxel: float) -> list[float]:
    """Per moving part, the angle (deg) between its measured motion's axis and the true one, both
    measured as the final motion refinement does (recon/refine.py), from the true motion: a drawer's
    forward and backward translation fits, a door's rigid ICP (its hinge), coarse to fine."""
    from recon.motion_init import hinge_axis, icp, translation_fit

    labels = sorted(set(np.unique(np.concatenate([v.labels.ravel() for v in capture.train("start")]))) - {-1, static})
    out = []
    for k in labels:
        c = {s: np.vstack([v.points(v.mask & (v.labels == k))[0] for v in capture.train(s)]) for s in ("start", "end")}
        g = _truth_of(c, gt)
        T = g["motion"].copy()
        for vx in (2 * voxel, voxel):
            if g["type"] == "prismatic":
                _, _, tf = translation_fit(c["start"], c["end"], T[:3, 3], 2 * vx, vx)
                _, _, tb = translation_fit(c["end"], c["start"], -T[:3, 3], 2 * vx, vx)
                T[:3, 3] = (tf - tb) / 2
            else:
                T, _, _ = icp(c["start"], c["end"], T, 2 * vx, vx)
        d = T[:3, 3] / np.linalg.norm(T[:3, 3]) if g["type"] == "prismatic" else hinge_axis(T[:3, :3], T[:3, 3])[1]
        out.append(float(np.degrees(np.arccos(min(1.0, abs(float(d @ g["d"])))))))
    return out


def main() -> None:
    from recon.config import ReconConfig
    from recon.evaluate import load_trans_info
    from recon.poses import register_capture
    from twin.capture import load_capture
    from twin.synth.synthesize import SynthOptions

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="storage:3:31", type=common.object_specs,
                    help="category:parts:seed, comma-separated")
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--drift", action="store_true", help="the error drifts along the camera path")
    ap.add_argument("--out", type=Path, default=Path("bench_out/pose_draws"))
    ap.add_argument("--deg", type=float, default=0.5, help="pose error per view (deg, std), also stated as such")
    ap.add_argument("--mm", type=float, default=5.0, help="pose error per view (mm, std), also stated as such")
    ap.add_argument("--set", type=common.config_overrides, default=None,
                    help="ReconConfig fields for the registrations, field=value,... (e.g. register_photometric=0)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    opts = SynthOptions(pose_noise_deg=a.deg, pose_noise_mm=a.mm, pose_drift=a.drift)
    cfg = ReconConfig(pose_sigma_deg=a.deg, pose_sigma_mm=a.mm, **(a.set or {}))
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}; "
          f"{a.deg} deg / {a.mm} mm {'drift' if a.drift else 'i.i.d.'}, {a.draws} draws; set {a.set or {}}", flush=True)
    rows = []
    for cat, parts, seed in a.objects:
        obj = f"{cat}:{parts}:{seed}"
        root = common.ensure_capture(cat, int(parts), int(seed), a.out / "captures" / f"{cat}{parts}_s{seed}_exact")
        exact = load_capture(root, splits=("train",))
        gt = load_trans_info(root / "gt" / "trans.json")
        pts = np.vstack([v.points()[0] for v in exact.train("start")])
        voxel = max(float(np.linalg.norm(np.ptp(pts, 0))) / 400, 0.003)
        static = 0  # the synth labels the root part 0
        errs = {"exact": joint_errors(exact, gt, static, voxel), "given": [], "onto": [], "within": [], "within+onto": []}
        for d in range(a.draws):
            given = perturbed(exact, opts, np.random.default_rng([int(seed), 1000 + d]), pts.mean(0))
            within, _ = register_capture(given, cfg, d)
            for name, cap in (("given", given), ("onto", onto_canonical(given, cfg, static)), ("within", within),
                              ("within+onto", onto_canonical(within, cfg, static))):
                errs[name] += joint_errors(cap, gt, static, voxel)
            print(obj, d, {k: np.round(v[-2:], 3).tolist() for k, v in errs.items() if k != "exact"}, flush=True)
        row = {"object": obj, "drift": a.drift, "draws": a.draws, "deg": a.deg, "mm": a.mm, "set": a.set or {},
               **{k: {"mean": float(np.mean(v)), "max": float(np.max(v)), "n": len(v)} for k, v in errs.items() if v}}
        rows.append(row)
        with open(a.out / "results.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
    print("| object | error | joints x draws | exact | given | onto | within | within+onto |\n|---|---|---|---|---|---|---|---|")
    for r in rows:
        cells = " | ".join(f"{r[k]['mean']:.3f} (max {r[k]['max']:.2f})" for k in ("exact", "given", "onto", "within", "within+onto"))
        print(f"| {r['object']} | {r['deg']} deg / {r['mm']} mm {'drift' if r['drift'] else 'i.i.d.'} | {r['given']['n']} | {cells} |")


if __name__ == "__main__":
    main()
