"""Pieces the benchmark scripts share (run them as `python benchmarks/NAME.py`)."""

from __future__ import annotations

from pathlib import Path


def ensure_capture(category: str, parts: int, seed: int, folder: Path, **options) -> Path:
    """``folder`` holding a `twin synth` capture of ``category`` (object and capture seed ``seed``),
    synthesized unless it is already complete; ``options`` go to ``SynthOptions``."""
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    if not (folder / "gt" / "twin" / "twin.json").exists():
        synthesize(make_object(category, parts, seed), folder, SynthOptions(seed=seed, **options))
    return folder


def object_specs(text: str) -> list[tuple[str, int, int]]:
    """``category:parts:seed,...`` -> [(category, parts, seed)], each checked against the generator's
    categories and their allowed part counts, so a bad spec stops the run before it starts instead
    of halfway through a report."""
    import argparse

    from twin.synth.categories import CATEGORIES

    out = []
    for spec in filter(None, text.split(",")):
        bits = spec.split(":")
        if len(bits) != 3 or not bits[1].isdigit() or not bits[2].isdigit():
            raise argparse.ArgumentTypeError(f"{spec!r}: expected category:parts:seed (e.g. storage:3:101)")
        cat, parts, seed = bits[0], int(bits[1]), int(bits[2])
        if cat not in CATEGORIES:
            raise argparse.ArgumentTypeError(f"{spec!r}: unknown category {cat!r}; choose one of: {', '.join(CATEGORIES)}")
        if parts not in CATEGORIES[cat][1]:
            raise argparse.ArgumentTypeError(f"{spec!r}: {cat} is made with "
                                             f"{', '.join(map(str, CATEGORIES[cat][1]))} parts, not {parts}")
        out.append((cat, parts, seed))
    return out


def config_overrides(text: str) -> dict:
    """``field=value,field=value`` -> :class:`recon.config.ReconConfig` overrides; values are read as
    JSON when they parse (numbers, true/false), else kept as strings."""
    import argparse
    import json

    out = {}
    for item in filter(None, text.split(",")):
        key, sep, val = item.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"{text!r}: {item!r} is not field=value")
        try:
            out[key] = json.loads(val)
        except json.JSONDecodeError:
            out[key] = val
    return out
