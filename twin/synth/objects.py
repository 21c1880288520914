"""Seeded construction of a ground-truth twin with its two observed states (MPArt-90 protocol)."""

from __future__ import annotations

import numpy as np

from twin.errors import InputError
from twin.model import Twin
from twin.synth.builder import ObjectBuilder, interpenetrations
from twin.synth.categories import CATEGORIES

START_RANGE = (0.65, 0.75)  # normalised joint state of the start state (0 closed, 1 fully open)
END_RANGE = (0.35, 0.45)


def category_names() -> list[str]:
    return list(CATEGORIES)


def make_object(category: str, parts: int | None = None, seed: int = 0, max_tries: int = 20) -> Twin:
    """A procedural object of ``category`` with ``parts`` parts (base included), states drawn.

    Geometry and states are redrawn (from the same seeded stream) until no two parts
    interpenetrate at rest, at the start state or at the end state.
    """
    if category not in CATEGORIES:
        raise InputError(None, f"unknown category {category!r}; choose one of: {', '.join(CATEGORIES)}", "--category")
    gen, allowed, default = CATEGORIES[category]
    n = default if parts is None else int(parts)
    if n not in allowed:
        raise InputError(None, f"category {category!r} has {allowed[0]}-{allowed[-1]} parts, not {n}"
                         if len(allowed) > 1 else f"category {category!r} has exactly {allowed[0]} parts, not {n}",
                         "--parts")
    rng = np.random.default_rng(seed)
    for _ in range(max_tries):
        b = ObjectBuilder(category, rng)
        gen(b, n)
        twin = b.build(f"{category}_{n}p_s{seed}")
        assert len(twin.parts) == n, (category, n, len(twin.parts))
        if interpenetrations(twin, twin.zero_config()):
            continue
        for _ in range(max_tries):
            draw_states(twin, rng)
            if not any(interpenetrations(twin, twin.state_config(s)) for s in ("start", "end")):
                twin.provenance = {"source": "twin synth", "category": category, "parts": n, "seed": seed}
                return twin
    raise RuntimeError(f"could not build a collision-free {category} with {n} parts from seed {seed}")


def draw_states(twin: Twin, rng: np.random.Generator) -> None:
    """Set every movable joint's start/end state by the MPArt-90 protocol, within its limits."""
    for j in twin.movable_joints:
        span = j.upper - j.lower
        j.states = {"start": j.lower + span * rng.uniform(*START_RANGE),
                    "end": j.lower + span * rng.uniform(*END_RANGE)}


def urdf_object(path, seed: int, scale: float = 1.0) -> Twin:
    """The URDF at ``path`` as a ground-truth twin (lengths x ``scale``), its states drawn from ``seed``
    (what ``twin synth --urdf`` renders)."""
    from twin.urdf_import import load_urdf

    twin = load_urdf(path, scale)
    draw_states(twin, np.random.default_rng([seed, 3]))
    twin.provenance.update({"seed": seed})
    return twin
