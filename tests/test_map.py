"""Gait maps (issue 11): grids, per-point outcomes and reasons, the cache, executors, outputs."""

from __future__ import annotations

import copy
import json
import math
import shlex

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from twolink.experiment import map_run
from twolink.experiment.grid import (
    MAX_POINTS,
    GridAxis,
    axis_values,
    expand_grid,
    load_map_spec,
    map_of,
    reproduce_command,
    yaml_scalar,
)
from twolink.experiment.loader import SpecError, load_spec, parse_override, validate_mapping
from twolink.experiment.map_analysis import category
from twolink.experiment.map_run import PointCache, run_map
from twolink.experiment.points import MAP_COLUMNS, code_version, evaluate_point, point_key
from twolink.experiment.runner import run_experiment
from twolink.outputs.map_figures import metric_maps_figure, outcome_map_figure
from twolink.outputs.map_table import read_map_rows
from helpers import DROP_MAP_BASE, HOP_MAP_BASE

HOP_BASE = HOP_MAP_BASE
DROP_BASE = DROP_MAP_BASE


def _map(base, grid, **extra):
    data = copy.deepcopy(base)
    data["grid"] = grid
    data.update(extra)
    return data


def _write(tmp_path, data, name="map.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TWOLINK_CACHE_DIR", str(tmp_path / "cache"))


# --------------------------------------------------------------------------- grids


def test_axis_forms_and_rounding():
    assert axis_values(GridAxis(values=[1, "pi/2"])) == [1, "pi/2"]
    assert axis_values(GridAxis(start=0.0, stop=1.0, num=5)) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert axis_values(GridAxis(start=0.4, stop=0.7, step=0.1)) == [0.4, 0.5, 0.6, 0.7]  # stop included
    assert axis_values(GridAxis(start="pi/2", stop="pi", num=2)) == [pytest.approx(math.pi / 2), pytest.approx(math.pi)]
    coarse = axis_values(GridAxis(start=0.4, stop=0.62, num=12))
    fine = axis_values(GridAxis(start=0.4, stop=0.62, num=23))
    assert fine[::2] == coarse  # exactly: a finer grid shares the coarser grid's values (and cache)
    for bad in ({"start": 0, "stop": 1}, {"start": 0, "stop": 1, "num": 3, "step": 0.1},
                {"values": [1], "num": 2}, {"start": 1, "stop": 0, "step": 0.1}, {"stop": 1, "num": 2}):
        with pytest.raises(ValueError):
            GridAxis.model_validate(bad)


def test_cartesian_product_first_key_slowest():
    m = map_of(validate_mapping(_map(DROP_BASE, {"robot.m1": [1.0, 2.0, 3.0], "robot.m3": {"start": 5, "stop": 7, "num": 2}})))
    points = expand_grid(m)
    assert m.n_points == len(points) == 6
    assert [tuple(p.values.values()) for p in points] == [
        (1.0, 5.0), (1.0, 7.0), (2.0, 5.0), (2.0, 7.0), (3.0, 5.0), (3.0, 7.0)]
    for p in points:
        assert (p.spec.robot.m1, p.spec.robot.m3) == tuple(p.values.values())
        assert p.spec.kind == "simulate" and p.spec.expect == []
        # everything else is the base spec's
        assert p.spec.initial == m.base.initial and p.spec.simulation == m.base.simulation


@pytest.mark.parametrize("grid, key, words", [
    ({"robot.m1": [1.0, 2.0]}, "grid", "at least two keys"),
    ({"robot.m1": [1.0], "robot.mass": [1.0]}, "grid.robot.mass", "not a spec key"),
    ({"robot.m1": [1.0], "name": ["a"]}, "grid.name", "cannot vary"),
    ({"robot.m1": [1.0], "robot": [{}]}, "grid.robot", "overlaps"),
    ({"robot.m1": {"start": 1, "stop": 2}, "robot.m2": [1.0]}, "grid.robot.m1", "exactly one of num and step"),
    ({"robot.m1": {"start": 1, "stop": 2, "num": 200}, "robot.m2": {"start": 1, "stop": 2, "num": 200}},
     "grid", "40000 points, more than max_points"),
    ({"robot.m1": {"start": 1, "stop": 2, "num": 10}, "robot.m2": [1.0, 2.0], "max_points": 15},
     "grid", "20 points, more than max_points = 15"),
    ({"robot.m1": [1.0], "robot.m2": [1.0], "max_points": MAX_POINTS + 1}, "grid.max_points", "must be an integer"),
    ({"robot.m1": [1.0], "robot.m2": [1.0], "point_kind": "sweep"}, "grid.point_kind", "must be one of"),
    ({"robot.m1": {"start": 0, "stop": 1, "step": 1e-9}, "robot.m2": [1.0]}, "grid.robot.m1", "more than max_points"),
])
def test_grid_problems_name_file_and_key(tmp_path, grid, key, words):
    path = _write(tmp_path, _map(DROP_BASE, grid))
    with pytest.raises(SpecError) as info:
        load_map_spec(str(path))
    problems = info.value.problems
    assert any(p.file == str(path) and p.key_path == key and words in p.message for p in problems), problems


def test_base_problems_are_the_loaders(tmp_path):
    data = _map(DROP_BASE, {"robot.m1": [1.0], "robot.m2": [1.0]})
    data["robot"] = {"m1": -1}
    with pytest.raises(SpecError) as info:
        load_map_spec(str(_write(tmp_path, data)))
    assert [(p.key_path, p.message) for p in info.value.problems] == [("robot.m1", "must be > 0 (got -1)")]


# --------------------------------------------------------------------------- outcomes and reasons


def _hop(**changes):
    d = {k: copy.deepcopy(v) for k, v in HOP_BASE.items() if k not in ("kind",)}
    for key, value in changes.items():
        node = d
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return d


REASON_CASES = {
    # a hop that lands in its take-off configuration and recovers
    "hopped": (_hop(**{"simulation.t_final": 2.0}), "hopped", "hopped"),
    # a small orbit at an early phase takes off with too little angular momentum for any n of Eq. 6
    "eq6_no_solution": (_hop(**{"controller.orbit.amplitude": 0.48, "controller.orbit.phase": 2.5}),
                        "no_drift_cancellation", "eq6_no_solution"),
    # a large orbit: Eq. 6 has solutions, but no leg motion of the family keeps the masses up
    "no_clear_leg_motion": (_hop(**{"controller.orbit.amplitude": 0.60}), "no_drift_cancellation",
                            "no_clear_leg_motion"),
    # the hop of hop.yaml with a limit below the torque its flight plans need (about 214 N m
    # unlimited); the limit also changes the take-off, so not every lower limit ends so
    "torque_limit": (_hop(**{"controller.torque_limit": 180.0}), "no_drift_cancellation", "torque_limit"),
    # a start far off the reference: the regulator's first torque would need the ground to pull
    # the foot down, so it leaves at once with the centre of mass not rising
    "torque_lifts_foot_at_start": (_hop(**{"initial.dtheta1": -3.0, "simulation.t_final": 0.2}), "thrown_off",
                                   "torque_lifts_foot_at_start"),
    "slid": ({"name": "s", "initial": {"equilibrium": True}, "simulation": {"t_final": 1.5},
              "controller": {"type": "regulator", "orbit": {"amplitude": 0.15}}}, "slid", "slid"),
    "fell": ({"name": "f", "initial": {"y": 0.1, "theta1": 0.81, "theta2": 1.02}, "controller": {"type": "zero"},
              "simulation": {"t_final": 1.0}}, "fell", "fell"),
    # the pinned robot cannot follow this orbit: it is not buildable without allow_under_ground
    "build_error": (_hop(**{"controller.orbit.allow_under_ground": False}), "build_error",
                    "controller.orbit.amplitude"),
}


@pytest.mark.parametrize("case", list(REASON_CASES))
def test_specs_constructed_for_a_reason_end_in_it(case):
    data, outcome, reason = REASON_CASES[case]
    row = evaluate_point(validate_mapping(data).resolved_dict())
    assert (row["outcome"], row["reason"]) == (outcome, reason), row["message"]
    assert row["message"]
    assert set(MAP_COLUMNS) <= set(row)


def test_invalid_and_unbuildable_points_are_outcomes(tmp_path):
    data = _map(HOP_BASE, {"controller.orbit.amplitude": [0.54, 3.5],
                           "controller.orbit.allow_under_ground": [True, False]})
    data["simulation"] = {"t_final": 0.05}
    result = run_map(validate_mapping(data), tmp_path / "out", quiet=True, use_cache=False)
    got = [(r["controller.orbit.amplitude"], r["controller.orbit.allow_under_ground"], r["outcome"], r["reason"])
           for r in result.rows]
    assert got == [(0.54, True, "stood", "stood"), (0.54, False, "build_error", "controller.orbit.amplitude"),
                   (3.5, True, "invalid", "controller.orbit.amplitude"),
                   (3.5, False, "invalid", "controller.orbit.amplitude")]
    assert "must be in [0, pi)" in result.rows[2]["message"]
    assert result.summary["points"] == {"total": 4, "computed": 2, "cached": 0, "invalid": 2}


# --------------------------------------------------------------------------- a map against single runs


@pytest.fixture(scope="module")
def hop_map(tmp_path_factory):
    """A 2 x 2 hop map (two hops, two planning failures) run once, through the in-process path."""
    tmp = tmp_path_factory.mktemp("hopmap")
    data = _map(HOP_BASE, {"controller.orbit.amplitude": [0.54, 0.60], "controller.orbit.phase": [2.5, 2.7]},
                expect=[{"metric": "hop_count", "min": 1}, {"metric": "outcome_counts.no_drift_cancellation", "min": 1}])
    path = _write(tmp, data)
    overrides = ["simulation.t_final=2.0"]  # the file says 1.0 s; the reproduce commands must carry this
    m = load_map_spec(str(path), overrides)
    result = run_map(load_spec(path, overrides), tmp / "out", quiet=True, cache_dir=tmp / "cache",
                     spec_path=str(path), overrides=overrides)
    return m, result, tmp


def test_each_point_equals_the_same_spec_run_alone(hop_map, tmp_path):
    m, result, _ = hop_map
    assert {r["outcome"] for r in result.rows} >= {"hopped", "no_drift_cancellation"}
    for point, row in zip(expand_grid(m), result.rows):
        spec = point.spec.model_copy(update={"outputs": point.spec.outputs.model_copy(update={"report": False})})
        alone = run_experiment(spec, tmp_path / f"p{point.index}", quiet=True)
        metrics = alone.summary["metrics"]
        assert row["outcome"] == alone.outcome
        assert row["reason"] == (metrics["reason"] or alone.outcome)
        for name in MAP_COLUMNS:
            if name != "peak_torque":
                assert row[name] == metrics.get(name), name
        u = pq.read_table(tmp_path / f"p{point.index}" / "trajectory.parquet").column("u").to_numpy()
        assert row["peak_torque"] == float(np.nanmax(np.abs(u)))


def test_parquet_and_figures_come_from_the_rows(hop_map):
    m, result, tmp = hop_map
    out = tmp / "out"
    rows, axes = read_map_rows(out / "map.parquet")
    assert rows == result.rows and axes == m.axes
    table = pq.read_table(out / "map.parquet")
    assert table.column_names[:6] == ["index", *m.keys, "outcome", "reason", "message"]
    assert table.schema.field("advance").metadata[b"unit"] == b"m"
    assert table.schema.field("controller.orbit.phase").metadata[b"unit"] == b"rad"
    assert table.schema.metadata[b"twolink.code_version"].decode() == code_version()
    for name in ("outcome_map.png", "metric_maps.png", "report.md", "summary.json", "spec.yaml"):
        assert (out / name).is_file()
    # the outcome map's cells are the rows' categories; the heat maps' cells the hops' metrics
    units = {k: "rad" for k in m.keys}
    fig = outcome_map_figure(rows, m.axes, units)
    categories = sorted({category(r) for r in rows})
    cells = np.asarray(fig.axes[0].collections[0].get_array()).reshape(2, 2)  # (phase, amplitude)
    for r in rows:
        i, j = m.axes[1][1].index(r["controller.orbit.phase"]), m.axes[0][1].index(r["controller.orbit.amplitude"])
        assert cells[i, j] == categories.index(category(r))
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == [f"{c} ({sum(category(r) == c for r in rows)})" for c in categories]
    fig = metric_maps_figure(rows, m.axes, units, [("advance", "m")])
    cells = fig.axes[0].collections[0].get_array().reshape(2, 2)
    for r in rows:
        i, j = m.axes[1][1].index(r["controller.orbit.phase"]), m.axes[0][1].index(r["controller.orbit.amplitude"])
        if r["outcome"] == "hopped":
            assert cells[i, j] == r["advance"]
        else:
            assert np.ma.is_masked(cells[i, j])


def test_summary_report_and_reproduce_commands(hop_map):
    m, result, tmp = hop_map
    s = json.loads((tmp / "out" / "summary.json").read_text())
    assert s["expectations_passed"] and result.passed
    metrics = s["metrics"]
    hops = [r for r in result.rows if r["outcome"] == "hopped"]
    assert metrics["hop_count"] == len(hops)
    amp = metrics["hop_extent"][0]
    assert (amp["min"], amp["max"]) == (min(r["controller.orbit.amplitude"] for r in hops),
                                        max(r["controller.orbit.amplitude"] for r in hops))
    best = metrics["best"]["largest_advance"]
    assert best["value"] == max(r["advance"] for r in hops)
    # the command reproduces the point's spec exactly
    words = shlex.split(best["command"])
    assert words[:3] == ["twolink", "run", m.file]
    raw = yaml.safe_load(open(m.file))
    overrides = words[3:]
    assert overrides[:4] == ["simulation.t_final=2.0", "kind=simulate", "grid=null", "expect=[]"]
    spec = load_spec(m.file, overrides)  # what `twolink run` loads from the command
    assert spec.kind == "simulate" and spec.grid is None and spec.expect == []
    assert spec.name == f"{m.name}-point{best['index']}"
    point = expand_grid(m)[best["index"]]
    assert point_key(spec.resolved_dict()) == point_key(point.spec.resolved_dict())
    # the paper-like hop: each statement with its measured value and verdict, in the report
    pl = metrics["paper_like"]
    report = (tmp / "out" / "report.md").read_text()
    assert "## The hop most like the paper (Section 3.2)" in report
    assert len(pl["statements"]) == pl["of"] >= 5
    for st in pl["statements"]:
        assert st["verdict"] in ("agrees", "differs", "n.a.")
        assert f"| {st['statement']} |" in report and st["measured"].replace("|", "\\|") in report
    assert pl["agrees"] == sum(st["verdict"] == "agrees" for st in pl["statements"])
    assert pl["command"] in report and best["command"] in report
    at = [report.index(f"- **{name}**") for name in metrics["best"]]  # in summary.json's order
    assert len(at) == 4 and at == sorted(at)


@pytest.mark.parametrize("value", [0.1, 1e-05, 1.5e-07, 1e16, -2.5, 3, True, "pi - 0.5", [-5, -5, -5, -5]])
def test_yaml_scalar_reads_back(value):
    assert parse_override(f"k={yaml_scalar(value)}")[1] == value


# --------------------------------------------------------------------------- cache and resume


def _drop_map(values_m1=(1.0, 2.0, 3.0), values_m3=(5.0, 7.0)):
    return validate_mapping(_map(DROP_BASE, {"robot.m1": list(values_m1), "robot.m3": list(values_m3)}))


def test_interrupted_map_resumes_with_only_the_missing_points(tmp_path, monkeypatch):
    m = _drop_map()
    calls = []
    real = map_run.evaluate_point

    def flaky(spec):
        if len(calls) == 2:
            raise KeyboardInterrupt("SIGINT")
        calls.append(spec["robot"])
        return real(spec)

    monkeypatch.setattr(map_run, "evaluate_point", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_map(m, tmp_path / "out", quiet=True)
    assert not (tmp_path / "out").exists()  # nothing half-written
    monkeypatch.setattr(map_run, "evaluate_point", lambda spec: (calls.append(spec["robot"]), real(spec))[1])
    resumed = run_map(m, tmp_path / "out", quiet=True)
    assert (resumed.computed, resumed.cached) == (4, 2) and len(calls) == 6
    assert len({json.dumps(c, sort_keys=True) for c in calls}) == 6  # no point computed twice
    fresh = run_map(m, tmp_path / "fresh", quiet=True, use_cache=False)
    assert fresh.rows == resumed.rows and fresh.computed == 6
    # a finer grid computes only its new points; a re-run computes nothing
    finer = run_map(_drop_map(values_m3=(5.0, 6.0, 7.0)), tmp_path / "finer", quiet=True)
    assert (finer.computed, finer.cached) == (3, 6)
    again = run_map(m, tmp_path / "out", quiet=True)
    assert (again.computed, again.cached) == (0, 6) and again.rows == fresh.rows


def test_cache_key_follows_the_spec_and_the_code(tmp_path):
    spec = expand_grid(map_of(_drop_map()))[0].spec.resolved_dict()
    renamed = dict(spec, name="other", description="x", outputs=dict(spec["outputs"], report=False))
    assert point_key(renamed) == point_key(spec)  # name, description, outputs do not change a result
    assert point_key(dict(spec, simulation=dict(spec["simulation"], t_final=0.2))) != point_key(spec)
    assert point_key(spec, "0.1.0+0000") != point_key(spec)
    cache = PointCache(tmp_path, code_version())
    row = {"outcome": "fell", "reason": "fell", "message": "fell", **dict.fromkeys(MAP_COLUMNS)}
    cache.put(point_key(spec), row)
    assert cache.get(point_key(spec)) == row
    assert PointCache(tmp_path, "0.1.0+other").get(point_key(spec)) is None  # new code: a miss
    cache._path(point_key(spec)).write_text("{not json")
    assert cache.get(point_key(spec)) is None  # a damaged entry is a miss, not a crash


# --------------------------------------------------------------------------- executors


def test_process_pool_and_dask_give_the_same_rows(tmp_path):
    distributed = pytest.importorskip("distributed")
    m = _drop_map()
    serial = run_map(m, tmp_path / "serial", quiet=True, use_cache=False)
    pool = run_map(m, tmp_path / "pool", quiet=True, use_cache=False, jobs=2)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        dask = run_map(m, tmp_path / "dask", quiet=True, use_cache=False, scheduler=cluster.scheduler_address)
    assert pool.rows == serial.rows
    assert dask.rows == serial.rows
    assert dask.summary["executor"].startswith("Dask scheduler")


def test_unreachable_scheduler_is_one_clear_error(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(map_run, "DASK_CONNECT_TIMEOUT", "0.5s")
    with pytest.raises(map_run.MapError, match="cannot connect to the Dask scheduler"):
        run_map(_drop_map(), tmp_path / "x", quiet=True, use_cache=False, scheduler="tcp://127.0.0.1:9")


def test_point_count_is_shown_first_and_progress_is_quiet_off_a_terminal(tmp_path, capsys):
    run_map(_drop_map(), tmp_path / "out", use_cache=False)
    out, err = capsys.readouterr()
    assert out.splitlines()[0] == "dropmap: 3 x 2 = 6 points over robot.m1, robot.m3 on 1 local process (cache off)"
    assert err == ""


def test_orbit_forces_points_equal_the_single_analysis(tmp_path):
    data = {"name": "cone", "kind": "map", "initial": {"equilibrium": True}, "controller": {"type": "regulator"},
            "analysis": {"amplitudes": [0.15], "scan": {"min": 0.05, "max": 0.45, "steps": 9}},
            "outputs": {"recording": False},
            "grid": {"robot.mu_s": [0.4, 0.6], "robot.m3": [7.0], "point_kind": "orbit_forces"}}
    spec = validate_mapping(data)
    m = map_of(spec)
    result = run_map(spec, tmp_path / "map", quiet=True, use_cache=False)
    assert (tmp_path / "map" / "metric_maps.png").is_file()
    for point, row in zip(expand_grid(m), result.rows):
        assert point.spec.kind == "orbit_forces"
        quick = point.spec.model_copy(update={"outputs": point.spec.outputs.model_copy(update={"report": False})})
        alone = run_experiment(quick, tmp_path / f"p{point.index}", quiet=True).summary["metrics"]
        assert row["outcome"] == "completed"
        for name in ("cone_exit_amplitude", "negative_fy_amplitude", "largest_valid_amplitude"):
            assert row[name] == alone[name]
    # friction matters for leaving the cone, not for Fy < 0
    by = {(r["robot.mu_s"], r["robot.m3"]): r for r in result.rows}
    assert by[(0.6, 7.0)]["cone_exit_amplitude"] > by[(0.4, 7.0)]["cone_exit_amplitude"]
    assert by[(0.6, 7.0)]["negative_fy_amplitude"] == by[(0.4, 7.0)]["negative_fy_amplitude"]


# --------------------------------------------------------------------------- command line


def _cli(*args):
    from click.testing import CliRunner

    from twolink.cli import main

    return CliRunner().invoke(main, list(args))


def test_cli_runs_a_map_and_rerenders_its_report(tmp_path):
    path = _write(tmp_path, _map(DROP_BASE, {"robot.m1": [1.0, 2.0], "robot.m3": [5.0, 7.0]},
                                 expect=[{"metric": "n_points", "equals": 4}]))
    out = tmp_path / "out"
    result = _cli("run", str(path), "--out", str(out), "--jobs", "1", "--cache-dir", str(tmp_path / "c"))
    assert result.exit_code == 0, result.output
    assert "dropmap: 2 x 2 = 4 points over robot.m1, robot.m3 on 1 local process" in result.output
    assert "expectations: all 1 passed" in result.output
    report = (out / "report.md").read_text()
    assert "## Grid" in report and "## Outcomes" in report and "outcome_map.png" in report
    rerun = _cli("report", str(out))
    assert rerun.exit_code == 0, rerun.output
    assert (out / "report.md").read_text() == report
    again = _cli("run", str(path), "--out", str(out), "--cache-dir", str(tmp_path / "c"))
    assert again.exit_code == 0 and json.loads((out / "summary.json").read_text())["points"]["cached"] == 4
    # a map in a batch, next to a single run
    batch = _cli("batch", str(path), "experiments/drop.yaml", "--out-root", str(tmp_path / "b"))
    assert batch.exit_code == 0, batch.output
    assert "n_points 4" in batch.output


def test_cli_map_problems_are_one_line_each(tmp_path):
    bad = _write(tmp_path, _map(DROP_BASE, {"robot.m1": [1.0], "robot.m4": [2.0]}), "bad.yaml")
    result = _cli("validate", str(bad))
    assert result.exit_code == 2
    assert result.output.strip() == f"{bad}: grid.robot.m4: 'robot.m4' is not a spec key (valid here: " \
        "m1, m2, m3, l1, l2, g, mu_s, mu_d, restitution)"
    good = _write(tmp_path, _map(DROP_BASE, {"robot.m1": [1.0], "robot.m3": [2.0]}), "good.yaml")
    for args, words in [
        (("run", "experiments/drop.yaml", "--jobs", "2"), "--jobs: only for kind: map"),
        (("run", str(good), "--jobs", "2", "--scheduler", "tcp://x:1"), "at most one of --jobs and --scheduler"),
    ]:
        result = _cli(*args)
        assert result.exit_code == 2 and words in result.output, result.output
    data = _map(DROP_BASE, {"robot.m1": [1.0], "robot.m3": [2.0]})
    data["kind"] = "simulate"
    result = _cli("validate", str(_write(tmp_path, data, "notmap.yaml")))
    assert result.exit_code == 2 and "grid: only used with kind: map" in result.output


def test_cli_unreachable_scheduler(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(map_run, "DASK_CONNECT_TIMEOUT", "0.5s")
    good = _write(tmp_path, _map(DROP_BASE, {"robot.m1": [1.0], "robot.m3": [2.0]}))
    result = _cli("run", str(good), "--out", str(tmp_path / "o"), "--no-cache", "--scheduler", "tcp://127.0.0.1:9")
    assert result.exit_code == 2
    assert result.output.count("\n") == 2  # the point count, then one line on the scheduler
    assert "twolink run: cannot connect to the Dask scheduler at tcp://127.0.0.1:9" in result.output
    assert not (tmp_path / "o").exists()


def test_grid_axes_can_be_overridden_on_the_command_line(tmp_path):
    path = _write(tmp_path, _map(DROP_BASE, {"robot.m1": [1.0, 2.0], "robot.m3": {"start": 5, "stop": 7, "num": 2}}))
    finer = load_map_spec(str(path), ["grid.robot.m3.num=3"])
    assert finer.axes == [("robot.m1", [1.0, 2.0]), ("robot.m3", [5.0, 6.0, 7.0])]
    stepped = load_map_spec(str(path), ["grid.robot.m3.num=null", "grid.robot.m3.step=0.5"])
    assert stepped.axes[1] == ("robot.m3", [5.0, 5.5, 6.0, 6.5, 7.0])
    more = load_map_spec(str(path), ["grid.robot.m2=[6, 8]"])
    assert more.keys == ["robot.m1", "robot.m3", "robot.m2"] and more.n_points == 8
    with pytest.raises(SpecError) as info:
        load_map_spec(str(path), ["grid.robot.m3.step=0.5"])
    assert [(p.key_path, p.message) for p in info.value.problems] == [
        ("grid.robot.m3", "a range needs exactly one of num and step")]


def test_list_valued_axes(tmp_path):
    data = _map(HOP_BASE, {"controller.poles": [[-5, -5, -5, -5], [-6, -6, -6, -6]], "initial.x": [0.0, 1.0]})
    data["simulation"] = {"t_final": 0.05}
    result = run_map(validate_mapping(data), tmp_path / "out", quiet=True, use_cache=False)
    assert [(r["controller.poles"], r["initial.x"]) for r in result.rows] == [
        ([-5, -5, -5, -5], 0.0), ([-5, -5, -5, -5], 1.0), ([-6, -6, -6, -6], 0.0), ([-6, -6, -6, -6], 1.0)]
    assert [b["value"] for b in result.summary["metrics"]["hop_band"]] == [[-5, -5, -5, -5], [-6, -6, -6, -6]]
    assert (tmp_path / "out" / "outcome_map.png").is_file()
