"""Joint accuracy against each sensor nuisance, one at a time and all together, with and without pose refinement.

For each object and nuisance, renders a `twin synth` capture (the cameras do not depend on the noise,
so every nuisance sees the same views), reconstructs it with the given labels (the capture's perfect
labels, inconsistent per-view masks, or none: motion discovery), and scores it with `twin eval`.
"unregistered" captures have the end state as a second recording in its own frame; the
reconstruction registers it back first (recon/recordings.py) and "pose error left" includes that.
"refinement" is what runs when the poses are stated uncertain (0.5 deg / 5 mm, as `twin reconstruct
--pose-noise-deg 0.5 --pose-noise-mm 5`): each state's views registered to each other on their
depth before the labels (recon/poses.py) and, after training, the other state's views registered
onto the canonical state's static part (recon/refine.py); `--set refine_poses=true` adds the
per-view corrections learned with the Gaussians (recon/camera_pose.py), `--set
register_views=false` leaves out the first step. "without" states them exact (the default). The
pose error left after refinement is measured against the exact cameras (the capture without pose noise).

    python benchmarks/robustness.py --out bench_out/robustness [--objects storage:3:23,...]
        [--nuisances none,depth,holes,flying,step,exposure,pose,drift,unregistered,all]
        [--labels capture|inconsistent|none] [--refinement both|on|off] [--set field=value,...]

Writes ``results.jsonl`` (one row per run, appended as each finishes) and prints a Markdown table.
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

NUISANCES = {
    "none": {},
    "depth": {"depth_noise_mm": 2.0},  # 2 mm at 1 m, growing with depth squared
    "holes": {"depth_holes": 0.05},
    "flying": {"flying_pixels": 0.5},
    "step": {"depth_step_mm": 1.0},
    "exposure": {"exposure_change": 0.1},
    "pose": {"pose_noise_deg": 0.5, "pose_noise_mm": 5.0},
    "drift": {"pose_noise_deg": 0.5, "pose_noise_mm": 5.0, "pose_drift": True},
    # issue 29's grid: smaller and larger pose error (stated as large as it is)
    "pose0.25": {"pose_noise_deg": 0.25, "pose_noise_mm": 2.5},
    "pose1": {"pose_noise_deg": 1.0, "pose_noise_mm": 10.0},
    "unregistered": {"unregistered": True},
    "pose+depth": {"pose_noise_deg": 0.5, "pose_noise_mm": 5.0, "depth_noise_mm": 2.0, "depth_holes": 0.05},
    # issue 25's acceptance: all of them at once
    "all": {"depth_noise_mm": 2.0, "depth_holes": 0.05, "flying_pixels": 0.5, "pose_noise_deg": 0.5,
            "pose_noise_mm": 5.0, "unregistered": True},
}
MASKS = {"capture": "consistent", "inconsistent": "inconsistent", "none": "none"}
LABELS = {"capture": "capture", "inconsistent": "auto", "none": "motion"}
# Refinement on: the capture's poses are stated as uncertain as the nuisance makes them (0.5 deg /
# 5 mm where it has no pose error, e.g. the exact captures, which measures what refining exact poses costs).
STATED = {"pose_sigma_deg": 0.5, "pose_sigma_mm": 5.0}


def stated(nuisance: str) -> dict:
    """The pose noise stated to the reconstruction for ``nuisance``, when refining."""
    n = NUISANCES[nuisance]
    return {"pose_sigma_deg": n.get("pose_noise_deg", STATED["pose_sigma_deg"]),
            "pose_sigma_mm": n.get("pose_noise_mm", STATED["pose_sigma_mm"])}


def true_cameras(cap_dir: Path, exact) -> dict[str, np.ndarray]:
    """Per state, the exact camera-to-world (V,4,4) of each train view of the capture in ``cap_dir``:
    its ``gt/cameras.json`` (``twin synth`` writes it); older captures, without it, have their views
    in the order of the ``exact`` capture's."""
    f = cap_dir / "gt" / "cameras.json"
    if f.exists():
        data = json.loads(f.read_text())
        return {s: np.array(data[s]["train"]) for s in ("start", "end")}
    return {s: np.stack([v.camera.c2w for v in exact.train(s)]) for s in ("start", "end")}


def pose_error(refined: dict | None, registered, exact, truth: dict[str, np.ndarray]) -> dict:
    """Mean rotation (deg) and object-centre displacement (mm) of the training cameras against the exact
    ones (``truth``, :func:`true_cameras`)."""
    from recon.poses import correction_size

    centre = np.vstack([v.points()[0][::50] for v in exact.train("start")]).mean(0)
    out = {}
    for s in ("start", "end"):
        est = (np.array(refined[s]["camera_to_world"]) if refined else
               np.stack([v.camera.c2w for v in registered.train(s)]))
        sizes = np.array([correction_size(a @ np.linalg.inv(t), centre) for a, t in zip(est, truth[s])])
        out[s] = [round(float(sizes[:, 0].mean()), 3), round(float(sizes[:, 1].mean()), 2)]
    return out


def run(category: str, parts: int, seed: int, nuisance: str, refine: bool, labels: str, work: Path,
        separate: bool = False, overrides: dict | None = None) -> dict:
    from recon.evaluate import evaluate
    from twin.app import pipeline
    from twin.capture import load_capture

    masks = MASKS[labels]
    base = work / "captures" / f"{category}{parts}_s{seed}"
    cap_dir = common.ensure_capture(category, parts, seed, base.with_name(base.name + f"_{nuisance}_{masks}"),
                                    masks=masks, **NUISANCES[nuisance])
    exact = load_capture(common.ensure_capture(category, parts, seed, base.with_name(base.name + "_exact")),
                         splits=("train",))
    truth = true_cameras(cap_dir, exact)
    cfg = pipeline.recon_config("cpu", **(stated(nuisance) if refine else {}), **(overrides or {}))
    t0 = time.perf_counter()
    row = {"object": f"{category}:{parts}:{seed}", "nuisance": nuisance + (" (as two recordings)" if separate else ""),
           "refinement": refine, "labels": labels, **({"overrides": overrides} if overrides else {})}
    try:
        cap = pipeline.load_capture(cap_dir)
        if separate:  # as `twin reconstruct --unregistered`: the states aligned on the static part first
            cap.state_frames = "separate"
        cap = pipeline.prepare_capture(cap, cfg, seed, part_ids=LABELS[labels] == "capture")
        part_labels = pipeline.find_labels(cap, LABELS[labels])
        rec = pipeline.run_reconstruction(cap, part_labels, cfg, seed=seed)
        res = evaluate(rec.twin, cap_dir)
        row.update({"metrics": res["mean"], "types_correct": res["types_correct"],
                    "joints": [{k: j[k] for k in ("gt_type", "pred_type", "axis_ang", "axis_pos", "part_motion")}
                               for j in res["joints"]],
                    "parts_found": len(rec.twin.parts),
                    "pose_error": pose_error(rec.log.get("pose_refinement"), cap, exact, truth),
                    "given_pose_error": pose_error(None, load_capture(cap_dir, splits=("train",)), exact, truth),
                    "between_recordings": {k: v for k, v in cap.meta["pose_registration"].get("between_recordings", {}).items()
                                           if k != "correction"}})
    except Exception as exc:  # a refusal (e.g. labels collapsed) is a result of the benchmark
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["seconds"] = round(time.perf_counter() - t0, 1)
    return row


def worst(joints: list[dict]) -> str:
    """The largest Axis Ang (deg) and Axis Pos (mm, revolute joints) over an object's matched joints."""
    ang = [j["axis_ang"] for j in joints if j["axis_ang"] is not None]
    pos = [j["axis_pos"] for j in joints if j["axis_pos"] is not None and j["gt_type"] == "revolute"]
    return f"{max(ang):.3f} / {100 * max(pos, default=0.0):.1f}" if ang else "--"


def table(rows: list[dict]) -> str:
    lines = ["| object | nuisance | labels | refinement | Axis Ang (deg) | Axis Pos (mm) | worst joint (deg / mm) | "
             "types right | CD-m | pose error left, start / end (deg, mm) | s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['object']} | {r['nuisance']} | {r['labels']} | {'yes' if r['refinement'] else 'no'} | "
                         f"refused: {r['error']} | | | | | | {r['seconds']:.0f} |")
            continue
        m, pe = r["metrics"], r["pose_error"]
        pos = "--" if m["axis_pos"] is None else f"{100 * m['axis_pos']:.1f}"  # None: no revolute joint matched
        lines.append(f"| {r['object']} | {r['nuisance']} | {r['labels']} | {'yes' if r['refinement'] else 'no'} | "
                     f"{m['axis_ang']:.3f} | {pos} | {worst(r.get('joints', []))} | "
                     f"{'yes' if r['types_correct'] else 'no'} | "
                     f"{m['cd_m']:.2f} | {pe['start'][0]:.2f}, {pe['start'][1]:.1f} / {pe['end'][0]:.2f}, {pe['end'][1]:.1f} | "
                     f"{r['seconds']:.0f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_out/robustness"))
    ap.add_argument("--objects", default="storage:3:23", type=common.object_specs,
                    help="category:parts:seed, comma-separated")
    ap.add_argument("--nuisances", default="none,pose", help=f"comma-separated of {', '.join(NUISANCES)}")
    ap.add_argument("--labels", default="capture", choices=tuple(MASKS),
                    help="capture (the synth's perfect labels), inconsistent (per-view masks) or none (motion discovery)")
    ap.add_argument("--refinement", default="both", choices=("both", "on", "off"))
    ap.add_argument("--as-separate", action="store_true",
                    help="reconstruct every capture as two recordings (`twin reconstruct --unregistered`): the end "
                         "state registered to the start one on the static part, also where they share a frame")
    ap.add_argument("--set", type=common.config_overrides, default=None,
                    help="ReconConfig fields for every run, field=value,... (e.g. register_views=true)")
    a = ap.parse_args()
    overrides = a.set or None
    a.out.mkdir(parents=True, exist_ok=True)
    modes = {"both": (False, True), "on": (True,), "off": (False,)}[a.refinement]
    rows = []
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')}", flush=True)
    for (cat, parts, seed) in a.objects:
        for nuisance in a.nuisances.split(","):
            for refine in modes:
                row = run(cat, parts, seed, nuisance, refine, a.labels, a.out, a.as_separate, overrides)
                rows.append(row)
                with open(a.out / "results.jsonl", "a") as f:
                    f.write(json.dumps(row, default=float) + "\n")
                print(json.dumps(row, default=float), flush=True)
    print(table(rows))


if __name__ == "__main__":
    main()
