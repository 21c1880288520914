"""Part discovery accuracy and time (the part-discovery issue's acceptance).

For objects of 2-7 parts (every part moving) and several seeds, the same object and cameras are
rendered with consistent masks (the ground truth), with per-view inconsistent masks (permuted ids,
random merges and splits) and with no masks. Discovered labels are scored against the consistent
ones after the best permutation of part ids (Hungarian): pixel accuracy per state, part count,
per-part IoU. With ``--hinges``, the motion initialisation (:func:`recon.pipeline.initial_motions`,
canonical state ``start``) also runs on each object's found labels, and every moving part's initial
motion is compared with the true one through the found part paired with it: the hinge line's distance
from the true line at the two ends of the part's span along it (cm; revolute parts), the axis angle
(deg; a slide's axis is the direction its points move) and the part's points moved wrong by (mm). This is the motion before training.
With ``--end-to-end`` a few objects are also reconstructed with discovered and with ground-truth
labels, side by side.

    python benchmarks/discovery_accuracy.py --seeds 3 --jobs 2 --out docs/part_discovery.md
    python benchmarks/discovery_accuracy.py --seeds 0 --end-to-end 2 --out docs/part_discovery_e2e.md
    python benchmarks/discovery_accuracy.py --pool heldout --modes none --hinges --jobs 2 --out bench_out/disc/report.md
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# This tree's own code first, ahead of an installed (editable) copy: run from a `git archive`
# snapshot, the benchmark must measure the snapshot, not the working tree it was taken from.
sys.path[:0] = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).resolve().parent)]
from recon.parts.labels import score_labels as score  # noqa: E402
import common  # noqa: E402
import heldout  # noqa: E402

OBJECTS = [("storage", 2), ("microwave", 2), ("laptop", 2), ("storage", 3), ("fridge", 3), ("oven", 3),
           ("table", 4), ("storage", 4), ("fridge", 4), ("storage", 5), ("table", 5), ("storage", 6), ("storage", 7)]


E2E_OBJECTS = [("microwave", 2), ("storage", 3), ("storage", 4), ("fridge", 3)]


def end_to_end(objects: list[tuple[str, int]], work: Path) -> list[str]:
    """Reconstruct the same capture with ground-truth labels, with labels made consistent from
    inconsistent per-view masks, and with labels found from motion without masks; return the
    markdown rows comparing their metrics, and the time of each discovery beside the time of the
    reconstruction that follows it (same process, same machine load)."""
    from recon.evaluate import evaluate
    from twin.app import pipeline

    keys = ("axis_ang", "axis_pos", "part_motion", "cd_s", "cd_m")
    md = ["## End to end: reconstruction with discovered vs ground-truth labels\n",
          "Same object, cameras and reconstruction seed; `cpu` profile. Each cell: ground-truth (consistent) labels / "
          "labels from inconsistent per-view masks / labels found from motion (no masks). Ratio: the worst "
          "discovered / ground-truth ratio over the metrics (each floored at 1e-3 of its unit, below which "
          "a metric is noise).\n",
          "| object | " + " | ".join(f"{k} GT / incons. / none" for k in keys) + " | ratio incons. | ratio none "
          "| discovery s incons. / none | reconstruction s GT / incons. / none |",
          "|---|" + "---|" * (len(keys) + 4)]
    for cat, n in objects:
        res, found = {}, {}
        for mode in ("consistent", "inconsistent", "none"):
            d = common.ensure_capture(cat, n, 0, work / f"{cat}{n}_{mode}", masks=mode)
            t0 = time.perf_counter()
            cap = pipeline.prepare_capture(pipeline.load_capture(d))
            labels = pipeline.find_labels(cap, "capture" if mode == "consistent" else "auto")
            t1 = time.perf_counter()
            rec = pipeline.run_reconstruction(cap, labels, pipeline.recon_config("cpu"), seed=0)
            found[mode] = t1 - t0
            res[mode] = (evaluate(rec.twin, d)["mean"], time.perf_counter() - t1)
            print(mode, cat, n, f"parts {labels.n_parts}", f"discovery {t1 - t0:.1f} s", f"reconstruction {res[mode][1]:.0f} s",
                  json.dumps(res[mode][0]), flush=True)
        g = res["consistent"][0]
        ratio = {m: max((res[m][0][k] / max(g[k], 1e-3) for k in keys), default=float("nan"))
                 for m in ("inconsistent", "none")}
        md.append(f"| {cat} {n}p | " + " | ".join(" / ".join(f"{res[m][0][k]:.3f}" for m in res) for k in keys)
                  + f" | {ratio['inconsistent']:.2f} | {ratio['none']:.2f} | "
                  + f"{found['inconsistent']:.1f} / {found['none']:.1f} | "
                  + " / ".join(f"{res[m][1]:.0f}" for m in res) + " |")
    return md + [""]


def hinge_errors(cap, labels, mapping: dict[int, int], gt_dir: Path) -> list[dict]:
    """Initial motions from found ``labels`` against the true motions (see the module docs).

    ``mapping``: found id -> true id (:func:`recon.parts.labels.score_labels`). A true moving part that
    no found part was paired with gets ``found: False``. Lengths in the rows: cm and mm as named.
    """
    import torch

    from recon.config import ReconConfig
    from recon.pipeline import _extent, initial_motions, training_views
    from twin.geometry import screw_from_motion
    from recon.metrics import axis_angle_error
    from twin.model import Twin

    cfg = ReconConfig()
    views = training_views(cap, labels, cfg.max_resolution, torch.device("cpu"))
    extent, _ = _extent(views)
    motions, _, _, _ = initial_motions(views, labels, cfg, "start", "end", extent, np.random.default_rng(0), [])
    gt = Twin.load(gt_dir)
    truth = heldout.true_motions(gt)
    found_for = {t: f for f, t in mapping.items()}
    rows = []
    for j in gt.movable_joints:
        p = gt.part(j.child)
        row = {"part": p.name, "type": j.type, "found": p.label in found_for}
        rows.append(row)
        if not row["found"]:
            continue
        M, x = truth[p.name]
        mo = motions[found_for[p.label]]
        F = np.eye(4)
        F[:3, :3], F[:3, 3] = mo.R, mo.T
        x_f, x_g = x @ F[:3, :3].T + F[:3, 3], x @ M[:3, :3].T + M[:3, 3]
        row["moved_wrong_mm"] = round(1000 * float(np.linalg.norm(x_f - x_g, axis=1).mean()), 2)
        d_g, o_g, _, _ = screw_from_motion(M)
        d_f, o_f, angle_f, _ = screw_from_motion(F)
        if j.type != "revolute":  # a slide's axis is where its points go (a found slide's tiny turn has a noise axis)
            d_f, d_g = (x_f - x).mean(0), (x_g - x).mean(0)
        # a found part that does not move has no axis to compare: never right
        row["axis_deg"] = round(axis_angle_error(d_f, d_g), 3) if np.linalg.norm(d_f) > 1e-9 else float("inf")
        if j.type == "revolute":
            s = (x - o_g) @ d_g
            ends = o_g + np.outer([s.min(), s.max()], d_g)  # the true line where the part spans it
            off = ends - o_f
            dist = np.linalg.norm(off - np.outer(off @ d_f, d_f), axis=1) if angle_f > 1e-9 else [np.inf]
            row["hinge_cm"] = round(100 * float(np.max(dist)), 3)
    return rows


def score_object(job: tuple[heldout.PoolItem, tuple[str, ...], bool, object, Path | None]) -> list[dict]:
    """The discovery paths ``modes`` on one object, scored against its consistent labels (and, with
    ``hinges``, the initial motions on the no-mask labels); ``parts_cfg``: the
    :class:`recon.parts.config.PartsConfig` (None: the defaults); ``cache``: a folder that keeps the
    synthesized captures between runs (None: a temporary one)."""
    from recon.parts import part_labels_for
    from twin.capture import STATES, load_capture

    item, modes, hinges, parts_cfg, cache = job
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        tmp = cache or Path(scratch)
        truth_dir = heldout.synthesize_item(item, Path(tmp) / f"{item.name}_gt", Path(tmp), masks="consistent")
        truth_cap = load_capture(truth_dir, splits=("train",))
        truth = {s: [v.labels for v in truth_cap.train(s)] for s in STATES}
        for mode in modes:
            d = heldout.synthesize_item(item, Path(tmp) / f"{item.name}_{mode}", Path(tmp), masks=mode)
            cap = load_capture(d, splits=("train",))
            t0 = time.perf_counter()
            try:
                pl = part_labels_for(cap, cfg=parts_cfg)
                r = score(pl.labels, truth)
                r.update(parts_found=pl.n_parts, source=pl.source, error=None, seconds=round(time.perf_counter() - t0, 2))
                if hinges and mode == "none":  # an initialisation that fails on found labels: their hinges are wrong
                    try:
                        r["hinges"] = hinge_errors(cap, pl, r["mapping"], d / "gt" / "twin")
                    except Exception as exc:  # noqa: BLE001
                        r["hinges"] = [{"part": "-", "type": "-", "found": False, "error": repr(exc)}]
            except Exception as exc:  # noqa: BLE001 - a failure is a data point, counted
                r = {"error": repr(exc), "parts_found": 0, "parts_true": item.parts, "accuracy": {}, "min_iou": 0.0,
                     "seconds": round(time.perf_counter() - t0, 2)}
            r.update(category=item.category, parts=item.parts, seed=item.seed, one_colour=item.one_colour,
                     tilt_deg=item.tilt_deg, mode=mode)
            rows.append(r)
    return rows


def worst(row: dict, key: str) -> float:
    """The largest ``key`` over a row's moving parts; inf where a true moving part was not found, 0 where
    no part has the key (no revolute part for ``hinge_cm``), nan for a row without hinge figures."""
    if "hinges" not in row:
        return float("nan")
    if not all(h["found"] for h in row["hinges"]):
        return float("inf")
    return max((h[key] for h in row["hinges"] if key in h), default=0.0)


def summary(rs: list[dict]) -> list[str]:
    """The figures of a set of runs of one discovery path, as markdown bullet lines."""
    ok = [r for r in rs if not r["error"]]
    count_right = sum(r["parts_found"] == r["parts_true"] for r in rs)
    acc = [min(r["accuracy"].values()) for r in ok if r["accuracy"]]
    md = [f"- runs: {len(rs)}, failed: {len(rs) - len(ok)}; part count right: {count_right}/{len(rs)} "
          f"({100 * count_right / max(len(rs), 1):.0f}%)",
          f"- pixel accuracy (worse state): mean {np.mean(acc) * 100:.2f}%, min {np.min(acc) * 100:.2f}%; "
          f"runs at >= 98%: {sum(a >= 0.98 for a in acc)}/{len(rs)}" if acc else "- no successful run",
          f"- per-part IoU: runs with every part >= 0.9: {sum(r['min_iou'] >= 0.9 for r in rs)}/{len(rs)}"]
    with_hinges = [r for r in rs if "hinges" in r]
    if with_hinges:
        rev = [r for r in with_hinges if any(h["type"] == "revolute" for h in r["hinges"])]
        md.append(f"- initial motions on these labels: objects whose worst hinge line is <= 1 cm: "
                  f"{sum(worst(r, 'hinge_cm') <= 1.0 for r in rev)}/{len(rev)} with a revolute part "
                  f"({len(rs) - len(with_hinges)} runs without labels to measure); every moving part within "
                  f"1 deg and 5 mm: {sum(worst(r, 'axis_deg') <= 1 and worst(r, 'moved_wrong_mm') <= 5 for r in with_hinges)}"
                  f"/{len(with_hinges)}")
    return md


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("docs/part_discovery.md"))
    ap.add_argument("--end-to-end", type=int, default=0, help="also reconstruct this many objects both ways")
    ap.add_argument("--e2e-objects", default="", help="comma-separated objects for --end-to-end instead of the "
                                                       "first N, e.g. storage4,fridge3")
    ap.add_argument("--modes", default="inconsistent,none", help="comma-separated discovery paths to score: "
                                                                  "inconsistent (per-view masks), none (no masks)")
    ap.add_argument("--pool", default="tuning", choices=("tuning", "heldout"),
                    help="tuning: the 13 development objects, seeds 0..--seeds-1; heldout: benchmarks/heldout.py's "
                         "report pool (--n procedural objects and --oblique doors from seed --start)")
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--oblique", type=int, default=6)
    ap.add_argument("--start", type=int, default=heldout.REPORT_SEED_START)
    ap.add_argument("--hinges", action="store_true", help="also the initial motions on the no-mask labels against "
                                                          "the true motions (hinge line, axis)")
    ap.add_argument("--only", default="", help="comma-separated pool item names to run (e.g. storage_5p_s943_1c); "
                                                "the rest of the pool is left out")
    ap.add_argument("--parts-options", type=Path, default=None, help="JSON part-label options, as twin reconstruct "
                                                                     "--parts-options reads them")
    ap.add_argument("--cache", type=Path, default=None, help="folder that keeps the synthesized captures between runs")
    ap.add_argument("--jobs", type=int, default=1, help="objects scored in parallel (times are then per process, "
                                                         "side by side)")
    args = ap.parse_args(argv)
    from twin.app.bench import machine

    e2e = E2E_OBJECTS[:args.end_to_end]
    if args.e2e_objects:
        try:
            e2e = [(name.rstrip("0123456789"), int(name[len(name.rstrip("0123456789")):]))
                   for name in args.e2e_objects.split(",")]
        except ValueError:
            ap.error(f"--e2e-objects: expected names like storage4,fridge3, got {args.e2e_objects!r}")

    if args.seeds == 0:  # only the end-to-end comparison
        if not e2e:
            ap.error("--seeds 0 needs --end-to-end N or --e2e-objects")
        md = ["# Part discovery end to end\n", f"{machine()}, {datetime.date.today()}; `python "
              f"benchmarks/discovery_accuracy.py {' '.join(sys.argv[1:] if argv is None else argv)}`\n"]
        md += end_to_end(e2e, Path("bench_out") / "part_discovery_e2e")
        args.out.write_text("\n".join(md) + "\n")
        return 0
    modes = tuple(m for m in args.modes.split(",") if m)
    if not modes or set(modes) - {"inconsistent", "none"}:
        ap.error(f"--modes: expected inconsistent and/or none, got {args.modes!r}")
    if args.pool == "heldout":
        items = heldout.report_pool(args.n, args.oblique, args.start)
    else:
        items = [heldout.PoolItem(cat, n, seed, one_colour=False) for cat, n in OBJECTS for seed in range(args.seeds)]
    if args.only:
        names = set(args.only.split(","))
        unknown = names - {it.name for it in items}
        if unknown:
            ap.error(f"--only: not in the pool: {sorted(unknown)}")
        items = [it for it in items if it.name in names]
    parts_cfg = None
    if args.parts_options:
        from recon.parts.config import read_parts_config

        parts_cfg = read_parts_config(args.parts_options)
    if args.cache:
        args.cache.mkdir(parents=True, exist_ok=True)
    jobs = [(item, modes, args.hinges, parts_cfg, args.cache) for item in items]
    rows = []
    with multiprocessing.Pool(args.jobs) as pool:
        for object_rows in pool.imap(score_object, jobs):
            for r in object_rows:
                rows.append(r)
                print(json.dumps({k: r[k] for k in ("category", "parts", "seed", "one_colour", "mode", "parts_found",
                                                    "min_iou", "seconds", "error", "hinges") if k in r}), flush=True)
    pool = (f"held-out pool of benchmarks/heldout.py ({len(items)} objects, seeds {args.start}+, half one colour, "
            f"oblique doors)" if args.pool == "heldout" else f"tuning objects, {args.seeds} seeds (0..) per object")
    md = ["# Part discovery accuracy\n", f"{machine()}, {datetime.date.today()}; `python benchmarks/discovery_accuracy.py "
          f"{' '.join(sys.argv[1:] if argv is None else argv)}`; {pool}; `twin synth` defaults (128 px, 32 views per "
          f"state); {args.jobs} object(s) at a time; accuracy = labelled pixels with the ground-truth part after the "
          f"best permutation of ids.\n"]
    for mode in modes:
        rs = [r for r in rows if r["mode"] == mode]
        with_hinges = any("hinges" in r for r in rs)
        md.append(f"## masks: {mode}\n")
        md += summary(rs)
        if any(r.get("one_colour") for r in rs):
            for name, group in (("parts of their own colours", [r for r in rs if not r.get("one_colour")]),
                                ("one colour for all parts", [r for r in rs if r.get("one_colour")])):
                md.append(f"- {name} ({len(group)} objects):")
                md += ["  " + line for line in summary(group)]
        md.append(f"- time: mean {np.mean([r['seconds'] for r in rs]):.1f} s, max {np.max([r['seconds'] for r in rs]):.1f} s\n")
        md.append("| object | seed | one colour | parts found / true | accuracy start | accuracy end | min IoU "
                  + ("| worst hinge (cm) | worst axis (deg) | worst moved (mm) " if with_hinges else "") + "| s | error |")
        md.append("|---|---|---|---|---|---|---|" + ("---|---|---|" if with_hinges else "") + "---|---|")
        for r in rs:
            a = r["accuracy"]
            md.append(f"| {r['category']} {r['parts']}p | {r['seed']} | {'yes' if r.get('one_colour') else 'no'} | "
                      f"{r['parts_found']} / {r['parts_true']} | "
                      f"{a.get('start', 0) * 100:.2f} | {a.get('end', 0) * 100:.2f} | {r['min_iou']:.3f} | "
                      + (" | ".join(f"{worst(r, k):.2f}" for k in ("hinge_cm", "axis_deg", "moved_wrong_mm")) + " | "
                         if with_hinges else "")
                      + f"{r['seconds']} | {(r['error'] or '')[:80]} |")
        md.append("")
    if e2e:
        md += end_to_end(e2e, Path("bench_out") / "part_discovery_e2e")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(md) + "\n")
    (args.out.with_suffix(".json")).write_text(json.dumps(rows, indent=1, default=float))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
