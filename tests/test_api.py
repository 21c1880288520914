"""The Python API: the README's example runs as written, and the API keeps the CLI's defaults."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_example() -> str:
    text = README.read_text()
    section = text[text.index("## From Python"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.slow
def test_the_readme_python_example_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(_readme_example(), str(README), "exec"), {"__name__": "readme_example"})
    manifest = (tmp_path / "api_demo" / "kitchen" / "twin_scene.json").read_text()
    assert '"cabinet_left"' in manifest and '"panda"' in manifest
    assert (tmp_path / "api_demo" / "kitchen" / "scene.usda").is_file()


def test_the_api_has_the_cli_defaults():
    import twin
    from twin.app import cli, pipeline

    rec = inspect.signature(twin.reconstruct).parameters
    cli_rec = inspect.signature(cli.reconstruct).parameters
    assert rec["labels"].default == cli_rec["labels"].default.default == "auto"
    assert rec["profile"].default == cli_rec["profile"].default.default == "cpu"
    assert rec["device"].default == cli_rec["device"].default.default == "cpu"
    assert twin.reconstruct is pipeline.reconstruct and twin.Scene is pipeline.Scene
    assert set(twin.__all__) >= {"load_capture", "reconstruct", "load", "export", "validate", "Scene"}


def test_the_api_raises_the_cli_s_errors(tmp_path):
    import twin

    for call, words in ((lambda: twin.reconstruct(tmp_path / "nope"), "no such capture folder"),
                        (lambda: twin.reconstruct(labels="magic"), "--labels"),
                        (lambda: twin.reconstruct(device="tpu"), "--device"),
                        (lambda: twin.export(tmp_path / "nope"), "no such twin folder"),
                        (lambda: twin.load(tmp_path / "nope"), "no such twin directory"),
                        (lambda: twin.validate(tmp_path / "nope"), "no such file or folder")):
        with pytest.raises(twin.TwinError, match=re.escape(words)):
            call()


def test_importing_the_data_model_pulls_in_no_heavy_layer():
    import subprocess
    import sys

    code = ("import sys, twin, twin.model, twin.capture; "
            "print(sorted(m for m in ('torch', 'mujoco', 'recon', 'export', 'sim_tests', 'twin.app') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
