"""Part meshes from the captured depth vs from the Gaussians' rendered depth, on one trained model.

Each capture is reconstructed once (`cpu` profile); the trained model is then meshed with every
``mesh_source`` (recon/mesh.py) and each resulting twin is scored with `twin eval`'s metrics, so the
rows differ only in where the part surfaces come from.

    python benchmarks/mesh_sources.py --objects table:2:2 storage:5:0 --out docs/mesh_sources.md
"""

from __future__ import annotations

import argparse
import datetime
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

SOURCES = ("capture", "gaussians")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["table:2:2", "storage:5:0"], help="category:parts:seed")
    ap.add_argument("--work", type=Path, default=Path("bench_out/mesh_sources"))
    ap.add_argument("--out", type=Path, default=Path("docs/mesh_sources.md"))
    args = ap.parse_args(argv)
    import recon.pipeline as pipeline
    from recon.config import ReconConfig
    from recon.evaluate import evaluate
    from recon.parts.labels import labels_from_capture
    from twin.app.bench import machine
    from twin.capture import load_capture
    from twin.model import Twin

    lines = ["# Part meshes: captured depth vs rendered Gaussians\n",
             f"{machine()}, {datetime.date.today()}; `python benchmarks/mesh_sources.py --objects "
             f"{' '.join(args.objects)}`. One reconstruction per capture (`cpu` profile, `twin synth` defaults), "
             "meshed with each `mesh_source`; same joints, only the surfaces differ.\n",
             "| object | seed | mesh_source | CD-s | CD-m | CD-w | mesh time (s) |", "|---|---|---|---|---|---|---|"]
    for spec in args.objects:
        cat, parts, seed = spec.split(":")
        parts, seed = int(parts), int(seed)
        cap_dir = common.ensure_capture(cat, parts, seed, args.work / f"{cat}_{parts}p_s{seed}")
        cap = load_capture(cap_dir, splits=("train",))
        trained = {}
        original = pipeline.twin_from_model

        def keep(model, views, canonical, cfg, *a, **kw):
            trained.update(model=model, views=views, canonical=canonical, cfg=cfg)
            return original(model, views, canonical, cfg, *a, **kw)

        pipeline.twin_from_model = keep
        try:
            pipeline.reconstruct(cap, labels_from_capture(cap), ReconConfig(), seed=seed)
        finally:
            pipeline.twin_from_model = original
        for source in SOURCES:
            t0 = time.perf_counter()
            twin = original(trained["model"], trained["views"], trained["canonical"],
                            replace(trained["cfg"], mesh_source=source), f"{cat}{parts}", {})
            dt = time.perf_counter() - t0
            with tempfile.TemporaryDirectory() as tmp:
                twin.save(tmp)
                m = evaluate(Twin.load(tmp), cap_dir)["mean"]
            lines.append(f"| {cat} {parts}p | {seed} | {source} | {m['cd_s']:.3f} | {m['cd_m']:.3f} | {m['cd_w']:.3f} "
                         f"| {dt:.0f} |")
            print(lines[-1], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
