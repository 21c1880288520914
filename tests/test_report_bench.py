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


def _fake_run(item, out, profile, threads):
    """A stand-in for run_item (no reconstruction): a row that depends only on the item, and a file per call."""
    (out / "calls").mkdir(parents=True, exist_ok=True)
    (out / "calls" / f"{item.name}_r{item.run_seed}_{len(list((out / 'calls').iterdir()))}").write_text("")
    a = float(item.parts + item.seed)
    return {"object": item.name, "category": item.category, "parts": item.parts, "group": group_of(item.parts),
            "seed": item.seed, "run_seed": item.run_seed, "error": "boom" if item.category == "laptop" else None,
            "metrics": {"axis_ang": a, "axis_pos": a / 10, "part_motion": a / 100, "cd_s": 1.0, "cd_m": a},
            "types_correct": True, "validated": True, "validation_failures": [], "wall_s": 1.0}


def test_bench_resumes_and_ray_gives_the_same_table_as_processes(tmp_path):
    import sys

    import ray.cloudpickle

    from twin.app.bench import local_runner, ray_runner, run_bench

    items = suite_items("small", 1, 0)[:4]  # microwave, laptop (its fake run fails), table, storage
    res = run_bench("small", 1, 2, tmp_path / "p", "tiny", runner=local_runner(2, _fake_run), items=items)
    assert len(list((tmp_path / "p" / "calls").iterdir())) == 4
    again = run_bench("small", 1, 2, tmp_path / "p", "tiny", runner=local_runner(2, _fake_run), items=items)
    assert again["meta"]["resumed"] == 3  # the three good objects are kept; the failed one runs again
    assert len(list((tmp_path / "p" / "calls").iterdir())) == 5
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray's workers cannot import tests/
    on_ray = run_bench("small", 1, 1, tmp_path / "r", "tiny", runner=ray_runner(None, 1, _fake_run), items=items)
    assert paper_table(on_ray["rows"]) == paper_table(res["rows"]) == paper_table(again["rows"])
    assert [r["object"] for r in on_ray["rows"]] == [r["object"] for r in res["rows"]]
    assert "Ray" in on_ray["meta"]["runner"]
    # Another profile is another run: nothing is taken from the first.
    other = run_bench("small", 1, 2, tmp_path / "p", "cpu", runner=local_runner(2, _fake_run), items=items)
    assert other["meta"]["resumed"] == 0


def test_bench_ray_option_parses_a_bare_flag_and_refuses_jobs(capsys):
    from twin.app.cli import _bare_ray, main

    assert _bare_ray(["bench", "--ray"]) == ["bench", "--ray", "local"]
    assert _bare_ray(["bench", "--ray", "--seeds", "2"]) == ["bench", "--ray", "local", "--seeds", "2"]
    assert _bare_ray(["bench", "--ray", "ray://head:10001"]) == ["bench", "--ray", "ray://head:10001"]
    assert main(["bench", "--ray", "--jobs", "2"]) == 2
    assert "--jobs is for one machine" in capsys.readouterr().err


def test_a_bench_whose_ray_cannot_be_reached_leaves_no_folder(tmp_path):
    from twin.app.bench import run_bench
    from twin.errors import InputError

    def unreachable(todo, out, profile):
        raise InputError(None, "cannot start or reach Ray at ray://nowhere:10001", "--ray")
        yield  # a generator, as the runners are

    with pytest.raises(InputError):
        run_bench("smoke", 1, 1, tmp_path / "b", "tiny", runner=unreachable)
    assert not (tmp_path / "b").exists()


def test_a_ray_client_address_is_tried_three_times_then_named_in_the_error():
    from twin.app.bench import RAY_CLIENT_ATTEMPTS, _connect
    from twin.errors import InputError

    class FlakyRay:
        def __init__(self, failures):
            self.failures, self.calls, self.shutdowns = failures, 0, 0

        def init(self, **kw):
            self.calls += 1
            if self.calls <= self.failures:
                raise ConnectionAbortedError("Initialization failure from server")

        def shutdown(self):
            self.shutdowns += 1

    rt = FlakyRay(RAY_CLIENT_ATTEMPTS - 1)
    _connect(rt, "ray://head:10001")
    assert rt.calls == RAY_CLIENT_ATTEMPTS
    rt = FlakyRay(RAY_CLIENT_ATTEMPTS)
    with pytest.raises(InputError, match=r"--ray: cannot start or reach Ray at ray://head:10001"):
        _connect(rt, "ray://head:10001")
    rt = FlakyRay(1)  # a local Ray or a GCS address: no retry
    with pytest.raises(InputError):
        _connect(rt, None)
    assert rt.calls == 1


def test_the_held_out_report_pool_uses_no_tuning_seed_and_covers_the_classes_it_claims():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import heldout

    from twin.synth.categories import CATEGORIES

    pool = heldout.report_pool(60, 6)
    assert len(pool) == 66 and not heldout.tuning_check(pool)
    assert len({it.seed for it in pool}) == len(pool)  # no seed reused
    assert {it.category for it in pool} == set(CATEGORIES) | {"oblique_door"}
    assert sum(it.one_colour for it in pool) == 33
    assert {it.parts for it in pool if it.category == "storage"} == {2, 4, 5, 6, 7}
    assert sum(it.parts >= 4 for it in pool) >= 20  # the many-part objects, where discovery fails
    assert all(2 <= it.parts <= 7 for it in pool)
    assert all(4.0 <= it.tilt_deg <= 25.0 for it in pool if it.category == "oblique_door")
    with pytest.raises(ValueError):
        heldout.report_pool(4, 0, start=5)


def test_discovery_accuracy_only_refuses_a_name_not_in_the_pool_before_any_work(tmp_path, capsys):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import discovery_accuracy

    with pytest.raises(SystemExit) as exc:
        discovery_accuracy.main(["--pool", "heldout", "--start", "900", "--only", "storage_5p_s943_1c,storage_5p_s9",
                                 "--out", str(tmp_path / "r.md")])
    assert exc.value.code == 2 and "storage_5p_s9" in capsys.readouterr().err
    assert not (tmp_path / "r.md").exists()
