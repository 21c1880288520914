"""Trace mask-free part discovery stage by stage on one `twin synth` object, against its ground truth.

For each call of the motion selection (and the cover with ``--cover``) it prints every motion
(translation in cm, or rotation angle) with the share of each true part's start points it fits
within the fit tolerance; with ``--rounds`` also each selection round (refits, what is dropped and
why); around the split it prints the label x true-part confusion of the fused points. This is how
the 2026-12-13 selection changes were found (docs/part_discovery.md, item 6). It reads ground truth,
so it is a benchmark tool, never part of ``twin reconstruct``.

    python benchmarks/discovery_trace.py table 5 1 --rounds
    python benchmarks/discovery_trace.py storage 7 0 --cache bench_out/disc_cache
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def _captures(category: str, parts: int, seed: int, cache: Path, one_colour: bool = False) -> tuple[Path, Path]:
    """Paths of the object's consistent-label and no-label captures, synthesized into ``cache`` once."""
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    tag = "_1c" if one_colour else ""
    dirs = {mode: cache / f"{category}{parts}_{seed}{tag}_{mode}" for mode in ("consistent", "none")}
    twin = None
    for mode, d in dirs.items():
        if not (d / "gt" / "trans.json").exists():
            twin = twin or make_object(category, parts, seed)
            synthesize(twin, d, SynthOptions(seed=seed, masks=mode, one_colour=one_colour))
    return dirs["consistent"], dirs["none"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("category")
    ap.add_argument("parts", type=int)
    ap.add_argument("seed", type=int)
    ap.add_argument("--cache", type=Path, default=None, help="folder that keeps the synthesized captures")
    ap.add_argument("--rounds", action="store_true", help="print each selection round")
    ap.add_argument("--cover", action="store_true", help="print the cover's candidates too")
    ap.add_argument("--one-colour", action="store_true", help="every part painted one colour (twin synth --one-colour)")
    args = ap.parse_args(argv)

    import recon.parts.motion as mp
    import recon.parts.selection as sp
    from twin.capture import STATES, load_capture
    from twin.geometry import geodesic_angle

    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache or Path(tmp)
        truth_dir, none_dir = _captures(args.category, args.parts, args.seed, cache, args.one_colour)
        truth_cap = load_capture(truth_dir, splits=("train",))
        cap = load_capture(none_dir, splits=("train",))
        truth: dict[str, np.ndarray] = {}

        def gt(scene) -> dict[str, np.ndarray]:
            """(M_s,) true part of each fused point: the label of the nearest ground-truth pixel."""
            if not truth:
                for s in STATES:
                    pts, lab = [], []
                    for v in truth_cap.train(s):
                        p, pix = v.points(v.labels >= 0)
                        pts.append(p)
                        lab.append(v.labels[pix[:, 0], pix[:, 1]])
                    truth[s] = np.concatenate(lab)[cKDTree(np.vstack(pts)).query(scene.clouds[s])[1]]
            return truth

        def name(m) -> str:
            a = np.degrees(geodesic_angle(m.R, np.eye(3)))
            return f"rot {a:6.2f} deg" if a > 0.01 else f"slide {np.linalg.norm(m.T) * 100:5.1f} cm {np.round(m.T * 100, 1)}"

        def fits(scene, models, tag):
            g = gt(scene)["start"]
            print(f"--- {tag}: {len(models)} motions; % of each true part's start points fit")
            for k, m in enumerate(models):
                ok = scene.fit(m)["start"][0] < scene.fit_tol
                print(f"  {k:2d} {name(m):36s}" + " ".join(f"{100 * ok[g == j].mean():6.1f}" for j in range(g.max() + 1)))

        def confusion(scene, labels, n, tag):
            g = gt(scene)
            for s in STATES:
                c = np.zeros((n, g[s].max() + 1), int)
                np.add.at(c, (labels[s], g[s]), 1)
                print(f"  {tag}, {s}: rows labels, columns true parts\n{c}")

        select, cover, split, needed = sp.select, sp.cover, mp.split_disconnected, sp.needed
        refit_labelled = sp.refit_labelled

        def traced_select(scene, models):
            fits(scene, models, "selection in")
            out = select(scene, models)
            fits(scene, out, "selection out")
            return out

        def traced_refit(scene, m, sel):
            new = refit_labelled(scene, m, sel)
            if new is not m:
                print(f"     refit {name(m)} -> {name(new)}")
            return new

        def traced_needed(scene, models, lab):
            need = needed(scene, models, lab)
            print(f"     need {np.round(need[1:]).astype(int).tolist()} (drop under {scene.min_size / 2:.0f})")
            return need

        def traced_split(scene, models, labels, moved):
            confusion(scene, labels, len(models), "before split")
            out, n = split(scene, models, labels, moved)
            confusion(scene, out, n, "after split")
            return out, n

        # Each stage's functions are looked up in the module that calls them.
        sp.select = mp.select = traced_select
        mp.split_disconnected = traced_split
        if args.rounds:
            sp.refit_labelled = mp.refit_labelled = traced_refit
            sp.needed = traced_needed
        if args.cover:
            sp.cover = lambda scene, cands: (fits(scene, cands, "cover candidates"), cover(scene, cands))[1]
        found = mp.discover_parts(cap)
        print(f"parts found: {found.n_parts} (true {args.parts})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
