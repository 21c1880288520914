"""Shared fixtures: small synthetic captures made once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
# Under pytest-xdist every worker gets its share of the cores for OpenMP (torch, open3d): with the
# default of all cores each, two workers on two cores spin-wait on each other's threads.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // _WORKERS)))


def _synth(root: Path, name: str, category: str, parts: int, seed: int = 0, **kw) -> Path:
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    out = root / name
    if not out.exists():
        opts = SynthOptions(**{"views": 16, "test_views": 2, "resolution": 96, "seed": seed, **kw})
        synthesize(make_object(category, parts, seed), out, opts)
    return out


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("synth")


@pytest.fixture(scope="session")
def storage_capture(synth_root) -> Path:
    """A 4-part storage object, consistent masks, 16+2 views per state at 96 px."""
    return _synth(synth_root, "storage4", "storage", 4, seed=1)


@pytest.fixture(scope="session")
def make_capture(synth_root):
    def make(name: str, category: str, parts: int, seed: int = 0, **kw) -> Path:
        return _synth(synth_root, name, category, parts, seed, **kw)

    return make
