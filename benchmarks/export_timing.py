"""Export time per object, cold and warm cache, beside obj2mjcf + CoACD on the same meshes.

For each object: the ground-truth twin of a `twin synth` capture (or each ``--twin`` folder, e.g. a
reconstructed twin) is exported to URDF, MJCF and USD with the default CoACD settings: once with an
empty cache (cold); once with another density, so that the whole export is redone but every part's
decomposition and the carving are read from the cache ("parts cached"); once more as the first
(warm: the whole export copied from the cache, :mod:`export.result_cache`), also timed as the
`twin export` command a user runs (a fresh Python process, imports included). Then the peer, `obj2mjcf --decompose` (pip install obj2mjcf, or
`pip install -e '.[bench]'`), converts the same part meshes (as OBJ) to MJCF with the same CoACD
threshold, in the same run, so the ratio is measured under the same load. obj2mjcf writes one
unarticulated MJCF per mesh and decomposes the meshes one after another; `twin export` writes the
articulated asset in three formats and decomposes parts in parallel (one per core), so the ratio
includes that parallelism -- both columns are wall time.

    python benchmarks/export_timing.py --out bench_out/export   # writes results.md / results.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OBJECTS = [("microwave", 2), ("storage", 5), ("storage", 10)]



def obj2mjcf_time(twin_dir: Path, work: Path, threshold: float) -> tuple[float | None, str]:
    """Wall seconds for obj2mjcf --decompose on the twin's part meshes, or None and why not."""
    exe = shutil.which("obj2mjcf") or str(Path(sys.executable).with_name("obj2mjcf"))
    if not Path(exe).exists():
        return None, "obj2mjcf not installed (pip install obj2mjcf)"
    import trimesh

    objs = work / "objs"
    objs.mkdir(parents=True)
    for ply in sorted((twin_dir / "meshes").glob("*.ply")):
        trimesh.load(ply, process=False).export(objs / f"{ply.stem}.obj")
    t0 = time.perf_counter()
    proc = subprocess.run([exe, "--obj-dir", str(objs), "--save-mjcf", "--decompose", "--overwrite",
                           "--coacd-args.threshold", str(threshold), "--coacd-args.seed", "0"],
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return None, f"obj2mjcf failed: {proc.stderr.strip().splitlines()[-1:]}"
    return wall, ""


def cli_time(twin_dir: Path, out: Path, cache_root: Path) -> float:
    """Wall seconds of ``twin export TWIN --out OUT`` in a fresh process, with the cache under ``cache_root``."""
    env = {**os.environ, "TWIN_CACHE_DIR": str(cache_root)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "twin", "export", str(twin_dir), "--out", str(out)], env=env, check=True,
                   capture_output=True)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench_out/export"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--twin", type=Path, action="append", default=None,
                    help="time these twin folders instead of the ground-truth objects (repeatable)")
    args = ap.parse_args(argv)
    from export import CollisionOptions, ExportOptions, export_twin
    from twin.app.bench import machine
    from common import ensure_capture

    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    started = datetime.datetime.now().isoformat(timespec="minutes")
    objects = ([(d.name, d) for d in args.twin] if args.twin else
               [(f"{c} {n}p", ensure_capture(c, n, args.seed, args.out / "captures" / f"{c}_{n}p_s{args.seed}",
                                            views=4, test_views=0) / "gt" / "twin") for c, n in OBJECTS])
    for label, twin_dir in objects:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            coll = CollisionOptions(cache_dir=tmp / "collision")  # where `twin export` looks with TWIN_CACHE_DIR=tmp
            opts = ExportOptions(collision=coll)
            t0 = time.perf_counter()
            res = export_twin(twin_dir, tmp / "cold", options=opts)
            cold = time.perf_counter() - t0
            t0 = time.perf_counter()
            export_twin(twin_dir, tmp / "parts", options=ExportOptions(collision=coll, density=opts.density + 1.0))
            parts_cached = time.perf_counter() - t0
            t0 = time.perf_counter()
            warm_res = export_twin(twin_dir, tmp / "warm", options=opts)
            warm = time.perf_counter() - t0
            cli = cli_time(twin_dir, tmp / "cli", tmp)
            pieces = sum(len(lk.collision) for lk in res.asset.links)
            fallbacks = sum(1 for lk in res.asset.links if lk.decomposition.method == "hull-fallback")
            peer, why = obj2mjcf_time(twin_dir, tmp / "peer", coll.threshold)
        row = {"object": label, "parts": len(res.asset.links), "pieces": pieces, "hull_fallbacks": fallbacks,
               "cold_s": round(cold, 2), "parts_cached_s": round(parts_cached, 2), "warm_s": round(warm, 2),
               "warm_from_cache": warm_res.asset is None, "warm_cli_s": round(cli, 2),
               "steps_cold_s": {k: round(v, 2) for k, v in res.asset.timings.items()},
               "obj2mjcf_s": None if peer is None else round(peer, 2), "peer_note": why}
        rows.append(row)
        print(json.dumps(row), flush=True)
    meta = {"machine": machine(), "started": started, "coacd": {"threshold": coll.threshold,
            "mcts_iterations": coll.mcts_iterations, "resolution": coll.resolution}, "jobs": os.cpu_count()}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    what = (f"twin folders {[str(d) for d in args.twin]}" if args.twin else
            f"Ground-truth twins of `twin synth` objects (seed {args.seed})")
    md = [f"Machine: {meta['machine']}. Started {started}. `python benchmarks/export_timing.py`. {what}; "
          f"default CoACD settings ({meta['coacd']}); `twin export` "
          f"writes URDF + MJCF + USD and decomposes {os.cpu_count()} parts at a time; obj2mjcf 0.0.25 writes one "
          f"MJCF per part, decomposing them one after another, same CoACD threshold.\n\n",
          "| object | convex pieces | twin export, cold cache (s) | parts cached (s) | warm (s) | warm, `twin export` "
          "command (s) | obj2mjcf + CoACD (s) | obj2mjcf / twin cold |\n|---|---|---|---|---|---|---|---|\n"]
    for r in rows:
        ratio = f"{r['obj2mjcf_s'] / r['cold_s']:.2f}" if r["obj2mjcf_s"] else r["peer_note"]
        peer = "–" if r["obj2mjcf_s"] is None else f"{r['obj2mjcf_s']:.1f}"
        md.append(f"| {r['object']} | {r['pieces']} | {r['cold_s']:.1f} | {r['parts_cached_s']:.1f} | {r['warm_s']:.2f} | "
                  f"{r['warm_cli_s']:.2f} | {peer} | {ratio} |\n")
    (args.out / "results.md").write_text("".join(md))
    print("".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
