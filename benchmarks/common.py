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
