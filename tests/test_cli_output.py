"""What the CLI prints is for people: progress lines when stderr is a pipe or a log file (one per stage, with the
elapsed time), and none of the simulators' or libraries' own chatter (warp's kernel-compilation lines,
RuntimeWarnings)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
NOISE = re.compile(r"Warp |Module .* load on device|pybullet build time|b3Warning|pxrInternal|"
                   r"RuntimeWarning|DeprecationWarning|UserWarning|Traceback")


def twin(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONWARNINGS="default")  # warnings shown unless twin silences them
    return subprocess.run([sys.executable, "-m", "twin.app.cli", *args], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=600)


def test_reconstruct_export_and_validate_report_progress_without_noise(make_capture, tmp_path):
    cap = make_capture("laptop cli.v2", "laptop", 2, views=6, test_views=1, resolution=48)  # not a valid twin name
    rec = twin("reconstruct", str(cap), "--out", str(tmp_path / "t"), "--profile", "tiny",
               "--pose-noise-deg", "0.5", "--pose-noise-mm", "5", "--corrected-capture", str(tmp_path / "poses"), cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    for stage in ("registering the camera poses", "finding the part labels", "warm-up (step", "soft (step",
                  "hard (step"):
        assert stage in rec.stderr, rec.stderr
    assert re.search(r"hard \(step \d+/\d+, \d+ s\)", rec.stderr)
    assert json.loads((tmp_path / "t" / "twin.json").read_text())["name"] == "laptop_cli_v2"
    # The refined poses are in the train log and written out as a capture that reads back.
    from twin.capture import load_capture

    log = json.loads((tmp_path / "t" / "train_log.json").read_text())
    fixed = load_capture(tmp_path / "poses", splits=("train",))
    assert any("registered to the" in e and "static surfaces" in e for e in log["events"]), log["events"]
    assert set(log["pose_registration"]) >= {"start", "end"}  # each state's views registered to each other first
    for state in ("start", "end"):
        logged = np.array(log["pose_refinement"][state]["camera_to_world"])
        np.testing.assert_allclose(np.stack([v.camera.c2w for v in fixed.train(state)]), logged, atol=1e-5)
        assert len(fixed.train(state)) == 6 and fixed.train(state)[0].depth.max() > 0
    exp = twin("export", str(tmp_path / "t"), "--out", str(tmp_path / "e"), "--collision", "hull", cwd=tmp_path)
    assert exp.returncode == 0, exp.stderr
    assert len(re.findall(r"decomposed \S+: \d+ convex pieces \(\S+, \d+ s\)", exp.stderr)) == 2, exp.stderr
    val = twin("validate", str(tmp_path / "e"), cwd=tmp_path)
    for out in (rec, exp, val):
        noisy = [ln for ln in (out.stdout + out.stderr).splitlines() if NOISE.search(ln)]
        assert not noisy, noisy
    assert "newton/usd" in val.stdout  # the warp-based simulator ran


def test_a_library_warning_does_not_reach_the_terminal(tmp_path):
    """A flat part makes trimesh warn (division by a zero volume) before twin refuses it: the user sees twin's
    one-line error only."""
    import trimesh

    from twin.synth.objects import make_object

    t = tmp_path / "t"
    make_object("laptop", 2, 0).save(t)
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]])
    flat.export(next((t / "meshes").glob("lid*.ply")))
    res = twin("export", str(t), "--out", str(tmp_path / "e"), "--collision", "hull", cwd=tmp_path)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [ln for ln in res.stderr.strip().splitlines() if "degenerate" in ln], res.stderr
