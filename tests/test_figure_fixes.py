"""Figure and caption defects found in issue 8, item 9, each checked on what is drawn."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from twolink.experiment.build import build
from twolink.experiment.kinds.simulate import simulate_figures
from twolink.experiment.kinds.sweep import KIND as SWEEP, sweep_figures
from twolink.experiment.loader import load_spec
from twolink.experiment.metrics import simulate_metrics
from twolink.outputs.figures import _wrap, configuration_figure, frame_times
from twolink.sim.hybrid import simulate

ROOT = Path(__file__).resolve().parents[1]


def _vertical_segments(line) -> list[tuple[float, float, float]]:
    x, y = (np.asarray(a, dtype=float) for a in line.get_data())
    ok = np.isfinite(x[:-1]) & np.isfinite(x[1:]) & np.isfinite(y[:-1]) & np.isfinite(y[1:])
    vertical = ok & (x[1:] == x[:-1]) & (np.abs(np.diff(y)) > 1e-9)
    return [(x[i], y[i], y[i + 1]) for i in np.flatnonzero(vertical)]


def test_wrap_does_not_carry_a_jump_at_an_event_to_the_edge() -> None:
    """A reference that jumps to another winding at an event (two samples at t = 1)."""
    t = np.array([0.0, 1.0, 1.0, 2.0])
    a = np.array([0.5, 0.6, 1.2 - 2 * np.pi, 1.3 - 2 * np.pi])
    tt, yy = _wrap(t, a)
    assert not np.any((tt == 1.0) & np.isfinite(yy) & ((yy < 0.1) | (yy > 6.0)))  # nothing drawn at 0 or 2 pi
    assert np.isnan(yy[(tt == 1.0)]).any()


@pytest.fixture(scope="module")
def hop():
    spec = load_spec(ROOT / "experiments" / "hop.yaml")
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    metrics, outcome = simulate_metrics(spec, setup, traj)
    return spec, setup, traj, metrics, outcome


def test_hop_configuration_figure_draws_no_vertical_segment(hop) -> None:
    """The theta2 panel drew a vertical red segment from 2 pi at touchdown (a wrap artifact)."""
    _, _, traj, _, _ = hop
    fig = configuration_figure(traj, wrap=True, reference_after="equilibrium")
    for ax in fig.axes[:2]:
        for line in ax.get_lines():
            if line.get_label() in ("simulated", "desired orbit", "equilibrium"):
                assert _vertical_segments(line) == [], (ax.get_ylabel(), line.get_label())


def test_frames_caption_names_the_frames_drawn_and_a_run_end_is_shown(tmp_path: Path, hop) -> None:
    spec, setup, traj, metrics, outcome = hop
    summary = {"metrics": metrics, "outcome": outcome}
    spec_dict = spec.resolved_dict()
    caption = dict((f, c) for c, f in simulate_figures(tmp_path, traj, setup.params, spec_dict, summary))["frames.png"]
    first, last = map(float, re.search(r"frames at t = ([\d.]+) to ([\d.]+) s", caption).groups())
    times = frame_times(metrics["takeoff_time"] - 0.16, metrics["landing_time"] + 0.4, 0.08)
    assert (first, last) == (round(times[0], 3), round(times[-1], 3))

    drop = load_spec(ROOT / "experiments" / "drop.yaml")
    dsetup = build(drop)
    dtraj = simulate(dsetup.params, dsetup.controller, dsetup.initial_state, dsetup.options)
    dmetrics, doutcome = simulate_metrics(drop, dsetup, dtraj)
    assert doutcome == "fell"
    figures = simulate_figures(tmp_path, dtraj, dsetup.params, drop.resolved_dict(),
                               {"metrics": dmetrics, "outcome": doutcome})
    caption = dict((f, c) for c, f in figures)["frames.png"]
    last = float(re.search(r"frames at t = [\d.]+ to ([\d.]+) s", caption).group(1))
    assert last == round(float(dtraj.t[-1]), 3) and "at the end of the run (fell)" in caption
    assert frame_times(0.0, float(dtraj.t[-1]), 0.08, include_end=True)[-1] == float(dtraj.t[-1])


SWEEP_DATA = {"parameter": "controller.orbit.amplitude", "controller": "hop",
              "rows": [{"index": i, "value": v, "outcome": o, "advance": a}
                       for i, (v, o, a) in enumerate([(0.5, "slid", None), (0.54, "hopped", 0.33)])]}


def test_sweep_axis_has_the_unit_of_the_swept_key(tmp_path: Path, monkeypatch) -> None:
    from twolink.outputs import figures

    labels = []
    real = figures.sweep_figure

    def spy(*args, **kwargs):
        fig = real(*args, **kwargs)
        labels.append(fig.axes[-1].get_xlabel())  # before save_figure clears it
        return fig

    monkeypatch.setattr(figures, "sweep_figure", spy)
    sweep_figures(tmp_path, SWEEP_DATA)
    assert labels == ["controller.orbit.amplitude [rad]"]


def test_sweep_report_does_not_show_the_swept_value_as_fixed() -> None:
    spec = load_spec(ROOT / "experiments" / "hop-amplitudes.yaml")
    spec_dict = spec.resolved_dict()
    summary = {"controller": "hop", "robot": spec.robot.to_parameters().as_dict(), "metrics": {}}
    rows = dict(SWEEP.report_parts(summary, spec_dict, SWEEP_DATA).run_rows)
    assert rows["orbit"] == "amplitude swept (see the sweep row), phase 2.7 rad"
    assert rows["sweep"].startswith("controller.orbit.amplitude over [0.4, ") and rows["sweep"].endswith("] rad")
    robot = {**spec_dict, "sweep": {"parameter": "robot.m1", "values": [2.0, 4.0]}}
    assert "m1 = swept (see the sweep row), m2 = 7 kg" in dict(SWEEP.report_parts(summary, robot, None).run_rows)["robot"]


def test_a_drops_rest_is_drawn_as_the_equilibrium_reference_not_the_orbit():
    """hop-drop.yaml: before its first excitation the regulator steers to the equilibrium; the
    configuration figure draws that stretch of the reference as the equilibrium, the orbit only
    from the excitation's start to the landing."""
    spec = load_spec(ROOT / "experiments" / "hop-drop.yaml")
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    metrics, _ = simulate_metrics(spec, setup, traj)
    start, landing = metrics["excitation_start"], metrics["landing_time"]
    assert start > 2.0
    fig = configuration_figure(traj, wrap=True, reference_after="equilibrium", orbit_from=start)
    ax = fig.axes[0]
    spans = {}
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        y = np.asarray(line.get_ydata(), dtype=float)
        x = x[np.isfinite(y)]
        if line.get_label() in ("desired orbit", "equilibrium") and x.size:
            lo, hi = spans.get(line.get_label(), (np.inf, -np.inf))
            spans[line.get_label()] = (min(lo, x.min()), max(hi, x.max()))
    assert spans["desired orbit"][0] >= start - 1e-9 and spans["desired orbit"][1] <= landing + 1e-9
    assert spans["equilibrium"][0] < start


def test_the_flight_plan_is_drawn_apart_from_the_orbit():
    """hop.yaml: the dashed theta2 in flight is the planned theta2_d, labelled as such."""
    spec = load_spec(ROOT / "experiments" / "hop.yaml")
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    fig = configuration_figure(traj, reference_after="equilibrium")
    flight = np.array([m.value == "flight" for m in traj.mode])
    (plan,) = [ln for ln in fig.axes[1].get_lines() if ln.get_label() == "flight plan"]
    y = np.asarray(plan.get_ydata(), dtype=float)
    planned = flight & np.isnan(traj.reference[:, 0]) & np.isfinite(traj.reference[:, 1])
    np.testing.assert_array_equal(y[np.isfinite(y)], traj.reference[planned, 1])
    orbit = [ln for ln in fig.axes[1].get_lines() if ln.get_label() == "desired orbit"]
    t_orbit = np.concatenate([np.asarray(ln.get_xdata(), dtype=float)[np.isfinite(ln.get_ydata())] for ln in orbit])
    assert t_orbit.max() <= traj.t[flight].min()


def test_a_bounce_after_landing_is_not_drawn_as_the_flight_plan():
    """hop.yaml bounces for 12 ms after its touchdown under the recovery law: that flight's
    reference is the equilibrium's, not the plan's."""
    spec = load_spec(ROOT / "experiments" / "hop.yaml")
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    landing = setup.controller.landings[0]
    bounce = [i for i, m in enumerate(traj.mode) if m.value == "flight" and traj.t[i] > landing]
    assert bounce  # the bounce exists
    fig = configuration_figure(traj, reference_after="equilibrium")
    (plan,) = [ln for ln in fig.axes[1].get_lines() if ln.get_label() == "flight plan"]
    x = np.asarray(plan.get_xdata(), dtype=float)[np.isfinite(np.asarray(plan.get_ydata(), dtype=float))]
    assert x.max() <= landing
