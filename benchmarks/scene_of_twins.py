"""Two reconstructed twins and a robot arm in one scene: `twin scene`'s MJCF and USD, validated.

Reconstructs two captures through the one pipeline (`twin.app.pipeline`, as `twin reconstruct` and
`twin export` do: labels auto, CoACD collision), places them facing a Franka Panda (the URDF that
ships with the pybullet wheel) on a table, writes the scene and runs `twin validate` on it. Prints and
writes the check table, the times and the scene's name counts.

    python benchmarks/scene_of_twins.py --out bench_out/scene [--profile cpu]
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
import time
from pathlib import Path

CAPTURES = [("demo", None), ("fridge", ("fridge", 2, 7))]  # (name, None = the bundled capture | (category, parts, seed))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench_out/scene"))
    ap.add_argument("--profile", default="cpu")
    args = ap.parse_args(argv)
    import mujoco
    import pybullet_data

    from common import ensure_capture
    from twin.app import pipeline
    from twin.app.bench import machine

    args.out.mkdir(parents=True, exist_ok=True)
    started = datetime.datetime.now().isoformat(timespec="minutes")
    exports, times = {}, {}
    for name, synth in CAPTURES:
        cap = pipeline.BUNDLED_CAPTURE if synth is None else ensure_capture(*synth, args.out / f"capture_{name}")
        t0 = time.perf_counter()
        tw = pipeline.reconstruct(cap, profile=args.profile, out=args.out / f"twin_{name}")
        t1 = time.perf_counter()
        pipeline.export(tw, args.out / f"twin_{name}" / "export")
        times[name] = {"reconstruct_s": round(t1 - t0, 1), "export_s": round(time.perf_counter() - t1, 1),
                       "parts": len(tw.parts), "joints": [j.type for j in tw.movable_joints]}
        exports[name] = args.out / f"twin_{name}" / "export"
        print(name, times[name], flush=True)
    scene = pipeline.Scene("kitchen")
    scene.add(exports["demo"], "cabinet", pos=(1.3, 0.5, 0.0), yaw=math.pi)
    scene.add(exports["fridge"], "fridge", pos=(1.3, -0.7, 0.0), yaw=math.pi)
    scene.add(f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf", "panda", pos=(0.0, 0.0, 0.75))
    scene.add_table("table", size=(0.6, 0.6, 0.75), pos=(0.0, 0.0, 0.0))
    t0 = time.perf_counter()
    files = scene.write(args.out / "kitchen")
    report = pipeline.validate(args.out / "kitchen")
    m = mujoco.MjModel.from_xml_path(str(files["mjcf"]))
    counts = {"bodies": m.nbody, "joints": m.njnt, "geoms": m.ngeom, "meshes": m.nmesh, "actuators": m.nu}
    result = {"started": started, "machine": machine(), "profile": args.profile, "twins": times,
              "scene_s": round(time.perf_counter() - t0, 2), "counts": counts, "ok": report.ok,
              "checks": report.to_json()["checks"]}
    (args.out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    print(report.table())
    print(json.dumps({k: v for k, v in result.items() if k != "checks"}, indent=1))
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
