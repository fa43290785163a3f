"""``kind: gait`` end to end through ``twolink run`` (issue 12): a short rest gait (1 s rests) of two hops with its
return map, checked against the dataset it saved; the report, the figures, the re-render and the
per-hop event labels."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from click.testing import CliRunner

from twolink.cli import main
from twolink.control.return_map import SECTION_COORDINATES
from twolink.control.stance import wrap_angle
from twolink.experiment.loader import SpecError, load_spec
from twolink.experiment.registry import get_kind
from twolink.model.kinematics import positions
from twolink.model.parameters import RobotParameters
from twolink.outputs.dataset import read_json
from twolink.outputs.report import format_value

SPEC = {
    "name": "gait-short",
    "kind": "gait",
    "initial": {"equilibrium": True},
    "controller": {
        "type": "hop", "phi": "pi - 0.5",
        "orbit": {"amplitude": 0.54, "phase": 2.7, "allow_under_ground": True},
        "gait": {"mode": "rest", "hops": 2, "rest_time": 1.0},
    },
    "simulation": {"t_final": 3.2, "max_step": 0.01},
    "return_map": {"tol": 1e-6, "fd_steps": [1e-4, 3e-5], "perturbed_starts": 1, "perturbed_hops": 2,
                   "cycle_time": 3.0},
    "expect": [{"metric": "hops_completed", "min": 2}, {"metric": "max_landing_error", "max": 1e-6}],
}
P = RobotParameters()
TWO_PI = 2.0 * math.pi


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("gait")
    spec = tmp / "gait.yaml"
    spec.write_text(yaml.safe_dump(SPEC))
    out = tmp / "run"
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def saved(run_dir):
    summary = read_json(run_dir / "summary.json")
    events = read_json(run_dir / "events.json")
    table = pq.read_table(run_dir / "trajectory.parquet").to_pydict()
    cols = {k: np.asarray(v) for k, v in table.items() if k != "mode"}
    return summary, events, cols, read_json(run_dir / "gait.json")


def _takeoffs_and_landings(events):
    pairs = []
    for i, e in enumerate(events):
        if e["mode_after"] == "flight" and e["mode_before"] in ("stance", "slide"):
            land = next(f for f in events[i + 1:] if f["kind"] == "touchdown")
            pairs.append((e, land))
    return pairs


def _row(cols, t, after):
    idx = np.nonzero(cols["t"] == t)[0]
    return int(idx[-1] if after else idx[0])


def test_the_run_writes_the_whole_gait(run_dir, saved):
    summary, events, cols, gait = saved
    for name in ("spec.yaml", "summary.json", "report.md", "trajectory.parquet", "events.json", "recording.rrd",
                 "gait.json", "gait_motion.png", "per_hop.png", "return_map.png"):
        assert (run_dir / name).is_file(), name
    assert summary["outcome"] == "completed" and summary["kind"] == "gait"
    assert summary["metrics"]["hops_completed"] == 2 == len(gait["hops"])
    assert all(e["passed"] for e in summary["expectations"])
    assert cols["t"][-1] == pytest.approx(3.2)  # the dataset covers the whole gait and the recovery after it


def test_each_hop_lands_in_its_takeoff_configuration_and_the_advances_add_up(saved):
    summary, events, cols, _ = saved
    pairs = _takeoffs_and_landings(events)
    assert len(pairs) == 2
    for to, land in pairs:
        a, b = _row(cols, to["t"], after=True), _row(cols, land["t"], after=False)
        d = np.array([cols["theta1"][b] - cols["theta1"][a], cols["theta2"][b] - cols["theta2"][a]])
        assert np.all(np.abs(wrap_angle(d)) < 1e-6), d
    hops = summary["metrics"]["hop_table"]
    last = _row(cols, pairs[-1][1]["t"], after=False)
    assert sum(h["advance"] for h in hops) == pytest.approx(cols["x"][last] - cols["x"][0], abs=1e-12)
    assert summary["metrics"]["total_advance"] == pytest.approx(cols["x"][last] - cols["x"][0], abs=1e-12)


def test_speed_and_cost_of_transport_equal_a_direct_computation_from_the_dataset(saved):
    summary, events, cols, gait = saved
    m = summary["metrics"]
    (_, land1), (_, land2) = _takeoffs_and_landings(events)
    i1, i2 = _row(cols, land1["t"], after=False), _row(cols, land2["t"], after=False)
    d = cols["x"][i2] - cols["x"][i1]
    assert m["average_speed"] == pytest.approx(d / (land2["t"] - land1["t"]), rel=1e-12)
    # W+ by the trapezoidal rule on the dataset's samples, each smooth piece on its own (events repeat a
    # time; the rest's end is a jump of the torque): the kinks of max(P, 0) cost O(dt^2)
    t, power = cols["t"][i1:i2 + 1], np.nan_to_num(cols["u"] * cols["dtheta2"])[i1:i2 + 1]
    cuts = sorted({0, t.size, *(np.nonzero(np.diff(t) <= 0)[0] + 1),
                   *(int(np.searchsorted(t, tb)) for tb in gait["law_changes"] if t[0] < tb < t[-1])})
    w_pos = sum(np.trapezoid(np.maximum(power[a:b], 0), t[a:b]) for a, b in zip(cuts[:-1], cuts[1:]))
    w_abs = sum(np.trapezoid(np.abs(power[a:b]), t[a:b]) for a, b in zip(cuts[:-1], cuts[1:]))
    weight = P.total_mass * P.g
    assert m["cost_of_transport"] == pytest.approx(w_pos / (weight * d), rel=0.01)
    assert m["cost_of_transport_absolute"] == pytest.approx(w_abs / (weight * d), rel=0.01)
    assert m["cost_of_transport_absolute"] > m["cost_of_transport"] > 0


def test_every_event_is_labelled_with_its_hop_in_the_dataset_and_the_recording(run_dir, saved):
    from test_outputs_recording import chunks_of

    _, events, _, gait = saved
    l1, l2 = gait["landing_times"]
    for e in events:
        expected = 1 if e["t"] <= l1 else 2 if e["t"] <= l2 else None  # none in the recovery after the gait
        assert e["detail"].get("hop") == expected, e
    assert any(e["detail"].get("hop") == 2 for e in events) and events[-1]["detail"].get("hop") is None
    (batch,) = chunks_of(run_dir / "recording.rrd", "/events")
    texts = [t[0] for t in batch.column("TextLog:text").to_pylist()]
    assert len(texts) == len(events)
    for text, e in zip(texts, events):
        hop = e["detail"].get("hop")
        assert (f"hop={hop}" in text) if hop is not None else ("hop=" not in text), text


def _section(report: str, title: str) -> str:
    return report.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def test_the_report_shows_the_summarys_values(run_dir, saved):
    summary, _, _, gait = saved
    report = (run_dir / "report.md").read_text()
    m = summary["metrics"]
    table = _section(report, "Per-hop table")
    rows = [line for line in table.splitlines() if re.match(r"\| \d+ \|", line)]
    assert len(rows) == 2
    for line, h in zip(rows, m["hop_table"]):
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        assert cells[1] == format_value(h["t_takeoff"], 6) and cells[2] == format_value(h["t_landing"], 6)
        assert cells[3] == str(h["n"]) and cells[6] == format_value(h["advance"], 4)
    metrics = _section(report, "Gait metrics")
    for key in ("average_speed", "stride_period", "cost_of_transport", "cost_of_transport_absolute", "distance"):
        assert format_value(m[key], 6) in metrics, key
    assert f"{m['hops_completed']} of 2" in metrics
    rm = _section(report, "Return map")
    st = gait["return_map"]["stability"]
    assert format_value(m["spectral_radius"], 6) in rm and m["spectral_radius"] == st["spectral_radius"]
    assert "**Spectral radius" in rm and ": stable**" in rm
    small = sorted((m for m in st["moduli"][1] if m < 0.01), reverse=True)  # the eigenvalues near 0, counted
    assert small and ", ".join(format_value(m, 3) for m in small) in rm
    assert (f"{len(small)} of the 6 eigenvalues have |λ| below 0.01" if len(small) > 1 else
            "One eigenvalue has |λ| below 0.01") in rm
    assert "trivially contracting" in rm
    assert format_value(gait["return_map"]["fixed_point"]["residual"], 3) in rm
    assert "dominant eigenvector" in rm
    assert "## Take-offs and the drift cancellation (Eq. 6)" in report
    assert "| 0.1 | 0.1 |" not in report  # (no stray table of defaults)


def test_the_fixed_point_is_a_fixed_point_and_the_eigenvalues_agree(saved):
    summary, _, _, gait = saved
    fp = gait["return_map"]["fixed_point"]
    assert fp["converged"] and summary["metrics"]["fixed_point_converged"] is True
    assert np.max(np.abs(np.subtract(fp["P"], fp["s"]))) <= fp["tolerance"] == 1e-6
    st = gait["return_map"]["stability"]
    assert st["eigenvalue_difference"] < 1e-2 and st["stable"] and st["spectral_radius"] < 1
    start = gait["return_map"]["perturbed_starts"][0]
    assert start["outcome"] == "converged"
    assert start["ratios"][-1] == pytest.approx(st["spectral_radius"], rel=0.2)  # the rate the radius predicts


def test_figures_are_drawn_from_the_saved_data(run_dir, saved):
    from twolink.outputs.gait_figures import gait_motion_figure, per_hop_figure, return_map_figure

    summary, _, cols, gait = saved
    data = get_kind("gait").load(run_dir, yaml.safe_load((run_dir / "spec.yaml").read_text()), summary)
    fig = gait_motion_figure(data.trajectory, P, gait["hops"])
    ax_x, ax_y = fig.axes[:2]
    assert np.array_equal(ax_x.lines[0].get_ydata(), cols["x"])
    com_y = positions(P, data.trajectory.state.T).com[1]
    assert np.allclose(ax_y.lines[0].get_ydata(), com_y) and np.allclose(com_y, cols["y_com"], atol=1e-12)
    assert len(ax_x.patches) == 2  # one shaded flight per hop
    fig = per_hop_figure(gait["hops"])
    assert np.array_equal(fig.axes[0].lines[0].get_ydata(), [h["advance"] for h in gait["hops"]])
    rm = gait["return_map"]
    fig = return_map_figure(gait["landings"], rm)
    c = rm["main_component"]
    star = next(line for line in fig.axes[0].lines if line.get_marker() == "*")
    assert star.get_xdata()[0] == rm["fixed_point"]["s"][c] and star.get_ydata()[0] == rm["fixed_point"]["P"][c]
    gait_line = fig.axes[0].lines[0]
    L = np.asarray(gait["landings"])
    assert np.array_equal(gait_line.get_xdata(), L[:-1, c]) and np.array_equal(gait_line.get_ydata(), L[1:, c])
    assert SECTION_COORDINATES[c] in fig.axes[0].get_xlabel()


def test_twolink_report_re_renders_byte_identically(run_dir):
    names = ("report.md", "gait_motion.png", "per_hop.png", "return_map.png")
    before = {n: (run_dir / n).read_bytes() for n in names}
    result = CliRunner().invoke(main, ["report", str(run_dir)])
    assert result.exit_code == 0, result.output
    for n in names:
        assert (run_dir / n).read_bytes() == before[n], n


def _problem(tmp_path, data) -> str:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError) as err:
        load_spec(path)
    return str(err.value)


def test_gait_spec_problems_are_one_line_each(tmp_path):
    no_gait = {**SPEC, "controller": {k: v for k, v in SPEC["controller"].items() if k != "gait"}}
    assert "controller.gait" in _problem(tmp_path, no_gait) and "required for kind: gait" in _problem(tmp_path, no_gait)
    simulate = {**SPEC, "kind": "simulate", "expect": []}
    assert "return_map" in _problem(tmp_path, simulate) and "only used with kind: gait" in _problem(tmp_path, simulate)
    bad = {**SPEC, "controller": {**SPEC["controller"], "gait": {"mode": "gallop"}}}
    assert "controller.gait.mode" in _problem(tmp_path, bad)
    same = {**SPEC, "return_map": {"fd_steps": [1e-4, 1e-4]}}
    assert "return_map.fd_steps" in _problem(tmp_path, same)


def test_the_python_api_reads_the_gait_back_with_its_trajectory(run_dir, saved):
    import twolink.api as api

    summary, _, cols, _ = saved
    res = api.open_run(run_dir)
    assert res.kind == "gait" and res.outcome == summary["outcome"]
    assert np.array_equal(res.trajectory.column("x").to_numpy(), cols["x"])
    assert res.metrics["hops_completed"] == 2


def test_a_continuous_gait_ends_at_the_takeoff_whose_p_theta1_T_leaves_every_window(tmp_path):
    """The continuous gait rejoining at 4.2 rad: the failing take-off's p_theta1 T is outside every
    window of Eq. 6 (the run says eq6_no_solution), the planned ones inside their n's window; the
    events after the last landing belong to the hop that failed."""
    data = {**SPEC, "name": "gait-continuous-short",
            "controller": {**SPEC["controller"], "gait": {"mode": "continuous", "hops": 8, "rejoin": 4.2}},
            "simulation": {"t_final": 6.0, "max_step": 0.01}, "outputs": {"recording": False, "report": False},
            "expect": [], "gait_search": {"amplitudes": [0.53, 0.54], "rejoin": ["nearest", 4.2]}}
    data.pop("return_map")
    spec = tmp_path / "c.yaml"
    spec.write_text(yaml.safe_dump(data))
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output
    summary = read_json(tmp_path / "run" / "summary.json")
    gait = read_json(tmp_path / "run" / "gait.json")
    events = read_json(tmp_path / "run" / "events.json")
    K = summary["metrics"]["hops_completed"]
    assert summary["outcome"] == "no_drift_cancellation" and summary["metrics"]["reason"] == "eq6_no_solution"
    assert 1 <= K < 8 and f"hop {K + 1} of 8 failed ({K} completed)" in summary["message"]
    tos = gait["takeoffs"]
    assert len(tos) == K + 1 and [t["hop"] for t in tos] == list(range(1, K + 2))
    windows = gait["drift_windows"]
    for t in tos[:-1]:
        w = next(w for w in windows if w["n"] == t["n"] and w["pT_min"] < t["p_theta1_T"] < w["pT_max"])
        assert w["n"] == 1
    last = tos[-1]["p_theta1_T"]
    assert tos[-1]["n"] is None and not any(w["pT_min"] < last < w["pT_max"] for w in windows)
    after = [e for e in events if e["t"] > gait["landing_times"][-1]]
    assert after and all(e["detail"]["hop"] == K + 1 for e in after)
    # the search ran the same gait: its run at (0.54, 4.2) is this run
    rows = gait["search"]
    assert summary["metrics"]["search_runs"] == 4 == len(rows)
    same = next(r for r in rows if r["amplitude"] == 0.54 and r["rejoin"] == 4.2)
    assert same["hops_completed"] == K and same["p_theta1_T"] == [t["p_theta1_T"] for t in tos]
    assert summary["metrics"]["search_max_hops"] == max(r["hops_completed"] for r in rows)
    assert sum(summary["metrics"]["search_endings"].values()) == 4

    from twolink.outputs.gait_figures import search_figure

    mesh = search_figure(rows).axes[0].collections[0]
    grid = np.asarray(mesh.get_array()).reshape(2, 2)  # rows: amplitudes 0.53, 0.54; columns: nearest, 4.2
    assert grid[1, 1] == K and grid.tolist() == [[r["hops_completed"] for r in rows if r["amplitude"] == a]
                                                 for a in (0.53, 0.54)]


def test_the_drift_windows_are_where_eq6_has_its_solutions():
    """A p_theta1 T inside a listed window of (n, j) is exactly where the planner's Eq. 6 search finds (n, j)."""
    from twolink.control.holonomy import drift_cancellations, dynamic_phase_bounds
    from twolink.model.dynamics import geometric_phase
    from twolink.experiment.kinds.gait import drift_windows

    windows = drift_windows(P, 3)
    psi = geometric_phase(P)
    for pT in np.r_[np.linspace(-9.9, -0.05, 300), np.linspace(0.05, 9.9, 300)]:  # both signs, as the planner
        listed = {(w["n"], w["j"]) for w in windows if w["pT_min"] < pT < w["pT_max"]}
        found = {(c.n, c.j) for c in drift_cancellations(psi, dynamic_phase_bounds(P, pT, 1.0), 3)}
        assert listed == found, pT
    assert (-1, -1) in {(w["n"], w["j"]) for w in windows if w["pT_min"] < -3.0 < w["pT_max"]}


def test_landing_sections_hold_the_angles_wherever_the_foot_starts(tmp_path, saved):
    """initial.x = 3.7 m: the landings' section coordinates are the landing angles (first one wrapped to
    [-pi, pi), the rest within pi of it), the same as from x = 0 (the dynamics do not depend on x), not
    wrapped around the foot's x."""
    data = {**SPEC, "name": "gait-shifted", "initial": {"equilibrium": True, "x": 3.7},
            "outputs": {"recording": False, "report": False}, "expect": []}
    data.pop("return_map")
    spec = tmp_path / "x.yaml"
    spec.write_text(yaml.safe_dump(data))
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output
    gait = read_json(tmp_path / "run" / "gait.json")
    table = pq.read_table(tmp_path / "run" / "trajectory.parquet").to_pydict()
    cols = {k: np.asarray(v) for k, v in table.items() if k != "mode"}
    L = np.asarray(gait["landings"])
    assert L.shape == (2, 6) and cols["x"][0] == 3.7
    for s, t in zip(L, gait["landing_times"]):
        i = _row(cols, t, after=False)
        assert cols["x"][i] > 3.9  # the foot is far from the angles' range
        for k, name in enumerate(("theta1", "theta2")):
            assert -math.pi <= s[k] < math.pi
            assert abs(wrap_angle(s[k] - cols[name][i])) < 1e-12
    assert np.allclose(L, saved[3]["landings"], atol=1e-6)  # as from x = 0


def test_the_main_component_weighs_the_eigenvector_by_each_coordinates_size():
    """The dominant eigenvector (0.5, 0, 0, 0.9, 0, 0) at a landing with dy = -3.6 m/s: relative to their sizes
    theta1 moves 0.5 per unit, dy 0.9 / 3.6 = 0.25, so theta1 is the component shown."""
    from twolink.experiment.kinds.gait import _main_component

    s = np.array([0.5, 1.8, 0.01, -3.6, -4.0, 7.8])
    V = np.eye(6)
    V[:, 0] = [0.5, 0.0, 0.0, 0.9, 0.0, 0.0]
    w = np.array([0.9, 0.1, 0.1, 0.05, 0.01, 0.0])
    assert _main_component(V, w, s[None, :]) == 0  # sizes from the last landing
    V[:, 0] = [0.2, 0.0, 0.0, 0.9, 0.0, 0.0]  # dy now 0.25 against theta1's 0.2
    assert _main_component(V, w, s[None, :], s) == 3  # sizes from the fixed point
