"""Two recordings, two frames (recon/recordings.py): the end recording registered to the start one,
against the transform `twin synth --unregistered` applied. The depth is prepared first as the
reconstruction prepares it (flying pixels dropped, noisy depth smoothed: twin.app.pipeline.prepare_capture).

    python benchmarks/recordings_registration.py [--objects storage:3:101,storage:3:102] [--nuisances none,depth,flying,pose,exposure,all,all+exposure] [--one-colour] [--part-ids]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]
import common  # noqa: E402

NUISANCES = {
    "none": {},
    "depth": {"depth_noise_mm": 2.0, "depth_holes": 0.05},
    "flying": {"flying_pixels": 0.5},
    "pose": {"pose_noise_deg": 0.5, "pose_noise_mm": 5.0},
    "exposure": {"exposure_change": 0.1},
    "all": {"depth_noise_mm": 2.0, "depth_holes": 0.05, "flying_pixels": 0.5, "pose_noise_deg": 0.5, "pose_noise_mm": 5.0},
    "all+exposure": {"depth_noise_mm": 2.0, "depth_holes": 0.05, "flying_pixels": 0.5, "pose_noise_deg": 0.5,
                     "pose_noise_mm": 5.0, "exposure_change": 0.1},
}


def main() -> None:
    from recon.config import ReconConfig
    from recon.data import without_depth_noise, without_flying_pixels
    from recon.poses import correction_size
    from recon.recordings import RegistrationError, register_recordings
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, one_coloured, render_capture

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="storage:3:101,storage:3:102", type=common.object_specs,
                    help="category:parts:seed, comma-separated")
    ap.add_argument("--nuisances", default=",".join(NUISANCES))
    ap.add_argument("--one-colour", action="store_true", help="every part painted the first part's colour")
    ap.add_argument("--part-ids", action="store_true",
                    help="register on the capture's largest labelled part (as `twin reconstruct --labels capture`)")
    a = ap.parse_args()
    print(f"# {platform.node()} {platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}\n")
    print("| object | nuisance | rotation error (deg) | translation error (mm) | overlap | best other fit | s |\n"
          "|---|---|---|---|---|---|---|")
    cfg = ReconConfig.cpu()
    for cat, parts, seed in a.objects:
        spec = f"{cat}:{parts}:{seed}"
        twin = make_object(cat, parts, seed)
        twin = one_coloured(twin) if a.one_colour else twin
        for n in a.nuisances.split(","):
            cap = render_capture(twin, SynthOptions(test_views=0, seed=seed, unregistered=True, **NUISANCES[n]))
            cap, _ = without_flying_pixels(cap, cfg.flying_rel)
            cap, _ = without_depth_noise(cap, cfg.denoise_ratio, cfg.denoise_edge)
            T = np.array(cap.meta["end_recording_frame"])
            centre = np.vstack([v.points()[0] for v in cap.train("start")]).mean(0)
            t0 = time.perf_counter()
            try:
                r = register_recordings(cap.train("start"), cap.train("end"), cfg, part_ids=a.part_ids)
            except RegistrationError as e:
                print(f"| {spec} | {n} | refused: {e} | | | | |")
                continue
            ang, mm = correction_size(r["correction"] @ T, centre)
            print(f"| {spec} | {n} | {ang:.3f} | {mm:.2f} | {r['overlap']:.2f} | {r['runner_up']:.2f} | "
                  f"{time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
