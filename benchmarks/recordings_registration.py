"""Two recordings, two frames (recon/recordings.py): the end recording registered to the start one,
against the transform `twin synth --unregistered` applied.

    python benchmarks/recordings_registration.py [--objects storage:3:101,storage:3:102] [--nuisances none,depth,flying,pose,all]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]

NUISANCES = {
    "none": {},
    "depth": {"depth_noise_mm": 2.0, "depth_holes": 0.05},
    "flying": {"flying_pixels": 0.5},
    "pose": {"pose_noise_deg": 0.5, "pose_noise_mm": 5.0},
    "all": {"depth_noise_mm": 2.0, "depth_holes": 0.05, "flying_pixels": 0.5, "pose_noise_deg": 0.5, "pose_noise_mm": 5.0},
}


def main() -> None:
    from recon.config import ReconConfig
    from recon.poses import correction_size
    from recon.recordings import RegistrationError, register_recordings
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, render_capture

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="storage:3:101,storage:3:102")
    ap.add_argument("--nuisances", default=",".join(NUISANCES))
    a = ap.parse_args()
    print(f"# {platform.node()} {platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}\n")
    print("| object | nuisance | rotation error (deg) | translation error (mm) | overlap | best other fit | s |\n"
          "|---|---|---|---|---|---|---|")
    for spec in a.objects.split(","):
        cat, parts, seed = spec.split(":")
        twin = make_object(cat, int(parts), int(seed))
        for n in a.nuisances.split(","):
            cap = render_capture(twin, SynthOptions(test_views=0, seed=int(seed), unregistered=True, **NUISANCES[n]))
            T = np.array(cap.meta["end_recording_frame"])
            centre = np.vstack([v.points()[0] for v in cap.train("start")]).mean(0)
            t0 = time.perf_counter()
            try:
                r = register_recordings(cap.train("start"), cap.train("end"), ReconConfig.cpu())
            except RegistrationError as e:
                print(f"| {spec} | {n} | refused: {e} | | | | |")
                continue
            ang, mm = correction_size(r["correction"] @ T, centre)
            print(f"| {spec} | {n} | {ang:.3f} | {mm:.2f} | {r['overlap']:.2f} | {r['runner_up']:.2f} | "
                  f"{time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
