"""twin report (the picture), twin bench's table and twin demo / report argument errors."""

from __future__ import annotations

import numpy as np
import pytest

from twin.app.bench import GROUPS, group_of, markdown, paper_table, suite_items


def _row(obj, parts, metrics=None, error=None, validated=True):
    return {"object": obj, "category": obj.split("_")[0], "parts": parts, "group": group_of(parts), "seed": 0,
            "run_seed": 0, "error": error, "metrics": metrics or {}, "types_correct": error is None,
            "validated": validated, "validation_failures": [], "wall_s": 1.0}


def test_paper_table_groups_and_means_and_keeps_failures():
    m = lambda a, cd: {"axis_ang": a, "axis_pos": 0.01, "part_motion": 0.1, "cd_s": 1.0, "cd_m": cd}
    rows = [_row("microwave_2p_s0", 2, m(1.0, 2.0)), _row("laptop_2p_s1", 2, m(3.0, 4.0)),
            _row("storage_5p_s2", 5, m(5.0, 6.0)), _row("storage_12p_s3", 12, error="RuntimeError: boom")]
    table = paper_table(rows)
    assert table["Axis Ang"]["2 Parts (2)"] == pytest.approx(2.0)
    assert table["CD-m"]["4-5 Parts (1)"] == pytest.approx(6.0)
    assert table["Axis Ang"]["3 Parts (0)"] is None  # an empty column is empty, not zero
    assert table["Axis Ang"]["6-20 Parts (0)"] is None  # the failed run is not averaged ...
    assert table["Axis Ang"]["All (3)"] == pytest.approx(3.0)
    md = markdown(rows, {"suite": "small", "machine": "m", "date": "d", "profile": "cpu", "objects": 4, "seeds": 1})
    assert "Failures: 1 of 4 runs" in md  # ... but it is counted and listed
    assert "storage_12p_s3" in md and "RuntimeError: boom" in md
    assert md.count("\n| ") >= 5 + 5 + 4  # both tables' rows and one row per object


def test_groups_cover_2_to_20_parts_and_suite_is_reproducible():
    assert [group_of(n) for n in (2, 3, 4, 5, 6, 20)] == ["2 Parts", "3 Parts", "4-5 Parts", "4-5 Parts",
                                                         "6-20 Parts", "6-20 Parts"]
    assert GROUPS[0][1] == 2 and GROUPS[-1][2] == 20
    full = suite_items("full", 1, 0)
    assert len(full) == 90 and full == suite_items("full", 1, 0)
    assert suite_items("full", 1, 1) != full
    counts = {g: sum(1 for it in full if group_of(it.parts) == g) for g, _, _ in GROUPS}
    assert counts == {"2 Parts": 34, "3 Parts": 21, "4-5 Parts": 24, "6-20 Parts": 11}


def test_report_shows_both_states_and_the_mujoco_render(make_capture, tmp_path):
    from twin.model import Twin
    from twin.app.report import make_report, render_mujoco, _viewpoint
    from export import CollisionOptions, ExportOptions, to_mjcf
    import matplotlib.image as mpimg

    cap = make_capture("report_microwave", "microwave", 2, seed=0, views=6, test_views=0)
    twin_dir = cap / "gt" / "twin"
    twin = Twin.load(twin_dir)
    out = make_report(twin_dir, capture=cap, out=tmp_path / "report.png")
    img = mpimg.imread(out)
    assert img.shape[0] > 400 and img.shape[1] > 400
    mjcf = to_mjcf(twin, tmp_path / "mj", ExportOptions(collision=CollisionOptions(method="hull", cache_dir=None)))
    shots = render_mujoco(mjcf, twin, _viewpoint(twin))
    # the door moves between the states, so the two keyframe renders differ, and neither is blank
    diff = np.abs(shots["start"] - shots["end"]).max(axis=-1)
    assert (diff > 0.1).mean() > 0.005
    for s in ("start", "end"):
        assert shots[s].std() > 0.02


def test_report_and_demo_refuse_bad_input(tmp_path, capsys):
    from twin.app.cli import main

    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["demo", "--capture", str(tmp_path / "nope")]) == 2
    assert main(["bench", "--suite", "huge"]) == 2
