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
