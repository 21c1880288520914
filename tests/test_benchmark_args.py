"""Benchmark scripts refuse a bad ``--objects`` spec before any work, with the allowed part counts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("spec, expected", [
    ("door:3:1", "door is made with 2 parts, not 3"),
    ("oven:4:1", "oven is made with 2, 3 parts, not 4"),
    ("sofa:2:1", "unknown category 'sofa'"),
    ("storage:3", "expected category:parts:seed"),
])
def test_robustness_refuses_an_object_the_generator_cannot_make(spec, expected, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "robustness.py"), "--objects", f"storage:3:1,{spec}",
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert expected in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()  # refused before the first (valid) object was run


def test_object_specs_reads_valid_specs():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import common
    finally:
        sys.path.pop(0)
    assert common.object_specs("storage:3:101,window:2:7") == [("storage", 3, 101), ("window", 2, 7)]
