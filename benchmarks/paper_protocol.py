"""The paper's protocol on this machine's CPU: what `twin reconstruct --profile paper` costs on an
800 px / 100-view capture (`twin synth --paper`), and what the `cpu` profile makes of that capture.

The paper's schedule is 14,000 steps (6,000 warm-up, 4,000 soft, 4,000 hard) with up to 300,000
Gaussians at 800x800, sized for a GPU. On a CPU one run of it is many hours, so this script times it
by parts, on the real code path at the real resolution:

1. the stages before training at 800 px (views, correspondences and initial motions);
2. one training step of each stage (`Trainer._step`, forward, backward and optimiser) with N Gaussians
   initialised from the capture as the reconstruction does, for N from the paper's 5,000 start to its
   300,000 cap (the first steps of each N are not timed: allocation warm-up);
3. the schedule's training time from those: between "N stays at its start" (a lower bound) and "N at
   the cap from the first densification on" (an upper bound), and a middle estimate with N growing
   linearly over the densification window to the cap;

and, for accuracy, runs the `cpu` profile (the default: images downscaled to 128 px) end to end on the
same capture and scores it with `twin eval` (the capture's perfect part labels).

    python benchmarks/paper_protocol.py --out bench_out/paper [--object storage:3:201] [--counts 5000,30000,100000,300000]
        [--steps 3] [--device cpu] [--skip-cpu-run]

Writes ``paper_protocol.json`` and prints a Markdown summary.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]
import common  # noqa: E402


def step_seconds(trainer, stage: str, steps: int) -> dict:
    """Mean seconds of one ``stage`` step over ``steps`` timed steps (after one untimed), and the pairs per step."""
    import torch

    states = [trainer.canonical] if stage == "warmup" else [trainer.canonical, trainer.other]
    trainer.step_count = 0
    trainer._step(stage, states[0])  # untimed: first-call allocations (and the soft stage's neighbour lists)
    times, pairs = [], []
    for i in range(steps):
        trainer.step_count = i + 1  # as the stage loops count: neighbour lists are rebuilt every knn_every steps
        t0 = time.perf_counter()
        losses, _ = trainer._step(stage, states[i % len(states)])
        if trainer.model.means.device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
        pairs.append(losses["pairs"])
    return {"seconds": float(np.mean(times)), "pairs": float(np.mean(pairs))}


def schedule_estimate(cfg, per_n: dict[int, dict[str, float]]) -> dict[str, float]:
    """Training seconds of the schedule of ``cfg`` from step times at measured Gaussian counts
    (``per_n[N][stage]`` s, interpolated linearly in N), under three growth models of N."""
    counts = sorted(per_n)

    def t(stage: str, n: float) -> float:
        return float(np.interp(n, counts, [per_n[c][stage] for c in counts]))

    lo, hi = counts[0], counts[-1]
    lower = cfg.warmup_steps * t("warmup", lo) + cfg.soft_steps * t("soft", lo) + cfg.hard_steps * t("hard", lo)
    upper = (cfg.densify_from * t("warmup", lo) + (cfg.warmup_steps - cfg.densify_from) * t("warmup", hi)
             + cfg.soft_steps * t("soft", hi) + cfg.hard_steps * t("hard", hi))
    steps = np.arange(cfg.warmup_steps)
    frac = np.clip((steps - cfg.densify_from) / max(1, cfg.densify_until - cfg.densify_from), 0, 1)
    grown = lo + frac * (hi - lo)
    middle = (float(np.sum([t("warmup", n) for n in grown[::50]]) * 50)
              + cfg.soft_steps * t("soft", hi) + cfg.hard_steps * t("hard", hi))
    return {"lower_s": lower, "middle_s": middle, "upper_s": upper}


def time_paper(cap_dir: Path, counts: list[int], steps: int, device: str, seed: int) -> dict:
    """Stage times before training and per-step training times of the paper profile at each N in ``counts``."""
    import torch

    from recon.config import ReconConfig
    from recon.parts.labels import labels_from_capture
    from recon.pipeline import new_trainer, prepare
    from twin.app import pipeline

    torch.manual_seed(seed)
    cfg = ReconConfig.paper()
    dev = torch.device(device)
    out: dict = {"stages_s": {}, "steps": {}}
    t0 = time.perf_counter()
    cap = pipeline.load_capture(cap_dir)
    prep = prepare(cap, labels_from_capture(cap), cfg, dev, seed)
    out["stages_s"]["motion_init"] = prep.timings["motion_init"]
    out["stages_s"]["load_and_views"] = time.perf_counter() - t0 - prep.timings["motion_init"]
    out["views"] = {s: len(v) for s, v in prep.views.items()}
    out["resolution"] = [prep.views[prep.canonical][0].width, prep.views[prep.canonical][0].height]
    for n in counts:
        trainer = new_trainer(prep, cfg.with_(init_points=n), dev, seed)
        model = trainer.model
        row = {"gaussians": model.n}
        for stage in ("warmup", "soft", "hard"):
            if stage == "hard":
                trainer._traj = trainer._trajectory_targets()
            row[stage] = step_seconds(trainer, stage, steps)
        out["steps"][n] = row
        print(f"  N={model.n}: " + ", ".join(f"{s} {row[s]['seconds']:.2f} s/step ({row[s]['pairs'] / 1e6:.1f} M pairs)"
                                           for s in ("warmup", "soft", "hard")), flush=True)
        del trainer, model
    per_n = {int(r["gaussians"]): {s: r[s]["seconds"] for s in ("warmup", "soft", "hard")} for r in out["steps"].values()}
    out["schedule"] = {"warmup_steps": cfg.warmup_steps, "soft_steps": cfg.soft_steps, "hard_steps": cfg.hard_steps,
                       "densify_from": cfg.densify_from, "densify_until": cfg.densify_until,
                       "max_gaussians": cfg.max_gaussians}
    out["training_estimate_s"] = schedule_estimate(cfg, per_n)
    return out


def cpu_run(cap_dir: Path, work: Path, seed: int) -> dict:
    """The `cpu` profile end to end on the capture, scored against its ground truth."""
    from recon.evaluate import evaluate
    from twin.app import pipeline

    t0 = time.perf_counter()
    twin = pipeline.reconstruct(cap_dir, profile="cpu", out=work / "twin_cpu", seed=seed)
    seconds = time.perf_counter() - t0
    res = evaluate(twin, cap_dir)
    m = res["mean"]
    return {"seconds": seconds, "axis_ang_deg": m["axis_ang"], "axis_pos_mm": 100 * m["axis_pos"],
            "part_motion": m["part_motion"], "cd_m": m["cd_m"], "cd_s": m["cd_s"], "types_correct": res["types_correct"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench_out/paper"))
    ap.add_argument("--object", default="storage:3:201", help="category:parts:seed of `twin synth` (held out)")
    ap.add_argument("--counts", default="5000,30000,100000,300000", help="Gaussian counts to time a step at")
    ap.add_argument("--steps", type=int, default=3, help="timed steps per stage and count")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--skip-cpu-run", action="store_true", help="only the paper profile's timing")
    args = ap.parse_args(argv)
    from twin.app.bench import machine
    from twin.synth.synthesize import SynthOptions

    category, parts, seed = args.object.split(":")
    args.out.mkdir(parents=True, exist_ok=True)
    started = datetime.datetime.now().isoformat(timespec="minutes")
    cap_dir = args.out / f"{category}{parts}_s{seed}_paper"
    t0 = time.perf_counter()
    fresh = not (cap_dir / "gt" / "twin" / "twin.json").exists()
    paper = SynthOptions.paper()  # `twin synth --paper`
    common.ensure_capture(category, int(parts), int(seed), cap_dir, views=paper.views, test_views=paper.test_views,
                          resolution=paper.resolution)
    result = {"machine": machine(), "started": started, "object": args.object, "device": args.device,
              "synth_s": time.perf_counter() - t0 if fresh else None}
    print(f"capture {cap_dir} ({'synthesized in %.0f s' % result['synth_s'] if fresh else 'reused'})", flush=True)
    result["paper"] = time_paper(cap_dir, [int(c) for c in args.counts.split(",")], args.steps, args.device, int(seed))
    if not args.skip_cpu_run:
        result["cpu_profile"] = cpu_run(cap_dir, args.out, int(seed))
    (args.out / "paper_protocol.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(summary(result))
    return 0


def summary(r: dict) -> str:
    """Markdown of a :func:`main` result."""
    p = r["paper"]
    est = p["training_estimate_s"]
    lines = [f"{r['machine']}; {r['started']}; `twin synth --paper` {r['object']} "
             f"({p['resolution'][0]}x{p['resolution'][1]}, {p['views']} training views), device {r['device']}", "",
             "| stage before training (paper profile, 800 px) | s |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in p["stages_s"].items()]
    lines += ["", "| Gaussians | warm-up s/step | soft s/step | hard s/step | pairs per step (soft) |", "|---|---|---|---|---|"]
    for row in p["steps"].values():
        lines.append(f"| {row['gaussians']} | {row['warmup']['seconds']:.2f} | {row['soft']['seconds']:.2f} | "
                     f"{row['hard']['seconds']:.2f} | {row['soft']['pairs'] / 1e6:.1f} M |")
    h = lambda s: f"{s / 3600:.1f} h"
    lines += ["", f"Training, the paper's {p['schedule']['warmup_steps'] + p['schedule']['soft_steps'] + p['schedule']['hard_steps']} "
                  f"steps: {h(est['lower_s'])} (N stays at its start) / {h(est['middle_s'])} (N grows linearly to the "
                  f"cap over the densification window) / {h(est['upper_s'])} (N at the cap from the first densification)"]
    if "cpu_profile" in r:
        c = r["cpu_profile"]
        lines += ["", f"`cpu` profile on the same capture (128 px, perfect capture labels): {c['seconds']:.0f} s, "
                      f"Axis Ang {c['axis_ang_deg']:.3f} deg, Axis Pos {c['axis_pos_mm']:.1f} mm, Part Motion "
                      f"{c['part_motion']:.3f}, CD-m {c['cd_m']:.2f}, CD-s {c['cd_s']:.2f}, types right: {c['types_correct']}"]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
