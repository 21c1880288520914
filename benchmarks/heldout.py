"""The held-out protocol: which objects tune the method and which report on it.

Tuning (development, debugging, threshold choices, regression cases named in tests) uses object
seeds 0-99 only. Reported figures come from the report pool: seeds from 100 up, never looked at
while a rule was being chosen. A figure measured on a tuning seed is labelled as such wherever it
appears (docs say which pool a table is on).

The report pool covers every procedural category (2-7 parts where the category allows), half of
the objects painted one colour for all parts (``twin synth --one-colour``: no part-coded hue), and
doors on oblique hinges (:mod:`twin.synth.oblique`, tilts drawn per seed, half one colour).

    from heldout import report_pool
    for item in report_pool(60): ...
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

TUNING_SEEDS = range(0, 100)
REPORT_SEED_START = 100


@dataclass(frozen=True)
class PoolItem:
    """One object of a pool. ``category`` is a procedural category or ``"oblique_door"``."""

    category: str
    parts: int
    seed: int
    one_colour: bool
    tilt_deg: float = 0.0

    @property
    def name(self) -> str:
        tag = "_1c" if self.one_colour else ""
        tilt = f"_tilt{self.tilt_deg:.0f}" if self.category == "oblique_door" else ""
        return f"{self.category}{tilt}_{self.parts}p_s{self.seed}{tag}"


def report_pool(n_procedural: int = 60, n_oblique: int = 6, start: int = REPORT_SEED_START) -> list[PoolItem]:
    """``n_procedural`` objects -- every category with its fewest and its most parts (up to 7), then
    4-7-part objects of the categories that have them -- seeds from ``start``, every other object
    one colour; then ``n_oblique`` oblique doors (tilt 4-25 degrees drawn from the seed, every
    other one colour)."""
    from twin.synth.categories import CATEGORIES

    if start < REPORT_SEED_START:
        raise ValueError(f"report seeds start at {REPORT_SEED_START}; seeds below are for tuning")
    cats = list(CATEGORIES)
    counts = {c: [p for p in CATEGORIES[c][1] if 2 <= p <= 7] for c in cats}
    # Every category twice (its fewest and its most parts), then the categories with 4 or more
    # parts in turn, their counts from 4 to 7 in turn: the many-part objects are where discovery fails.
    plan = [(c, counts[c][0]) for c in cats] + [(c, counts[c][-1]) for c in cats]
    many = [(c, p) for p in range(4, 8) for c in cats if p in counts[c]]
    plan += [many[i % len(many)] for i in range(max(0, n_procedural - len(plan)))]
    items = [PoolItem(c, p, start + i, one_colour=bool(i % 2)) for i, (c, p) in enumerate(plan[:n_procedural])]
    for i in range(n_oblique):
        seed = start + n_procedural + i
        tilt = float(np.random.default_rng([seed, 11]).uniform(4.0, 25.0))
        items.append(PoolItem("oblique_door", 2, seed, one_colour=bool(i % 2), tilt_deg=round(tilt, 1)))
    return items


def make_twin(item: PoolItem, work: Path):
    """The item's ground-truth twin with its two states drawn (an oblique door's URDF goes under ``work``)."""
    from twin.synth.objects import make_object, urdf_object

    if item.category != "oblique_door":
        return make_object(item.category, item.parts, item.seed)
    from twin.synth.oblique import write_oblique_door

    return urdf_object(write_oblique_door(work / "models" / item.name, item.tilt_deg), item.seed)


def synthesize_item(item: PoolItem, folder: Path, work: Path, **options) -> Path:
    """``folder`` holding the item's `twin synth` capture (``options`` go to ``SynthOptions``; the
    item's seed seeds the capture, its colouring sets ``one_colour``), synthesized unless complete."""
    from twin.synth.synthesize import SynthOptions, synthesize

    if not (folder / "gt" / "twin" / "twin.json").exists():
        synthesize(make_twin(item, work), folder, SynthOptions(seed=item.seed, one_colour=item.one_colour, **options))
    return folder


def tuning_check(items: list[PoolItem]) -> list[PoolItem]:
    """The items whose seed is a tuning seed (a report must have none)."""
    return [it for it in items if it.seed in TUNING_SEEDS]


def true_motions(gt) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each moving part of a ground-truth twin: its true motion from the start to the end state and its mesh
    vertices placed in the start state.

    Returns:
        ``{part name: (M (4,4) world motion, x (N,3) m)}`` for the child part of every movable joint.
    """
    ps, pe = gt.part_poses(gt.state_config("start")), gt.part_poses(gt.state_config("end"))
    out = {}
    for j in gt.movable_joints:
        p = gt.part(j.child)
        x = np.asarray(gt.mesh(p).vertices) @ ps[p.name][:3, :3].T + ps[p.name][:3, 3]
        out[p.name] = (pe[p.name] @ np.linalg.inv(ps[p.name]), x)
    return out
