"""Metrics helpers: refined minima and per-cycle slide distance."""

import numpy as np
import pytest

from twolink.control.prediction import interior_minima
from twolink.control.gait import lowest


def test_lowest_is_independent_of_the_sample_rate():
    def h(t):
        return 0.3 + 0.5 * (t - 0.137) ** 2 - 0.2 * np.sin(9 * t)

    def dh(t):
        return (t - 0.137) - 1.8 * np.cos(9 * t)

    fine = np.linspace(0, 1, 200001)
    truth = h(fine).min()
    for n in (12, 40, 200):
        t = np.linspace(0, 1, n)
        assert lowest(t, h(t), dh(t)) == pytest.approx(truth, abs=2e-4)
        assert lowest(t, h(t), dh(t)) < h(t).min() - 1e-4 or n == 200  # refinement below the samples
    # interior only: the end points (here the lowest values) do not count
    t = np.linspace(0, 1, 40)
    ramp = 1 - (t - 0.5) ** 2
    assert lowest(t, ramp, -2 * (t - 0.5), interior=True) == np.inf
    assert lowest(t, ramp, -2 * (t - 0.5)) == pytest.approx(0.75)


def test_lowest_after_a_take_off_from_rest():
    """Issue 19 item 14: h(0) = h'(0) = 0 and h ~ t^3 near 0 (a foot leaving the ground from rest),
    h' = t^2 (a - t)(b - t)(1 + k t): it rises, falls to its one interior minimum at t = b and rises
    again. With k > (a + b) / (a b) the t^4 term is positive, and a cubic through the first
    interval's end values dips below zero, where h only rises; that dip is no minimum of h."""
    from numpy.polynomial import Polynomial

    a, b, k = 0.4, 0.55, 6.5
    dh = Polynomial([0, 0, 1]) * Polynomial([a, -1]) * Polynomial([b, -1]) * Polynomial([1, k])
    h, ddh = dh.integ(), dh.deriv()  # h(0) = 0
    truth = h(b)  # the closed form: the antiderivative at the root b of h'
    assert h.coef[:4] == pytest.approx([0, 0, 0, a * b / 3]) and h.coef[4] > 0 and truth > 1e-3
    for n in (24, 60, 97):  # b between samples
        t = np.linspace(0.0, 1.0, n)
        dt = t[1]
        s = np.linspace(0.0, 1.0, 1001)
        cubic = h(dt) * (3 * s**2 - 2 * s**3) + dh(dt) * dt * (s**3 - s**2)  # through (0, 0, 0) and (h, h') at dt
        assert cubic.min() < 0.0  # the failing case
        assert lowest(t, h(t), dh(t), ddh(t), interior=True) == pytest.approx(truth, rel=0, abs=1e-9)
        assert lowest(t, h(t), dh(t), interior=True) == pytest.approx(truth, rel=0, abs=1e-6)  # cubic only
        assert lowest(t, h(t), dh(t), ddh(t)) == 0.0  # the end point h(0) counts without ``interior``


def test_interior_minima_excludes_end_points():
    s = np.linspace(0, 1, 101)
    foot = np.sin(np.pi * s) * (1.2 - np.cos(4 * np.pi * s))
    lows = interior_minima(foot)
    assert lows.size == 1 and lows[0] == pytest.approx(foot[50])


def test_every_reported_metric_is_known_and_typos_are_refused(tmp_path):
    from click.testing import CliRunner
    from helpers import FORCES_SPEC, SWEEP_SPEC

    from twolink.cli import main
    from twolink.experiment.loader import load_spec
    from twolink.experiment.metrics import known_metrics, known_outcomes
    from twolink.experiment.runner import run_experiment

    hop = (
        "name: hop\ninitial: {equilibrium: true}\n"
        "controller: {type: hop, orbit: {amplitude: 0.54, phase: 2.7, allow_under_ground: true}, torque_limit: 500}\n"
        "simulation: {t_final: 1.3}\noutputs: {recording: false, report: false}\n"
    )
    slide = ("name: slide\ninitial: {on_orbit: true}\ncontroller: {type: regulator, orbit: {amplitude: 0.15}}\n"
             "simulation: {t_final: 1.5}\noutputs: {recording: false, report: false}\n")
    for i, text in enumerate((hop, slide, FORCES_SPEC, SWEEP_SPEC)):
        path = tmp_path / f"s{i}.yaml"
        path.write_text(text)
        spec = load_spec(path)
        summary = run_experiment(spec, tmp_path / f"out{i}", quiet=True).summary
        assert set(summary["metrics"]) <= known_metrics(spec.kind, spec.controller.type), text
        assert summary["outcome"] in known_outcomes(spec.kind)
    assert summary["metrics"]  # the last (sweep) ran
    typo = tmp_path / "typo.yaml"
    typo.write_text(hop + "expect:\n  - {metric: advnce, min: 0.3}\n")
    result = CliRunner().invoke(main, ["validate", str(typo)])
    assert result.exit_code == 2 and "expect[0].metric" in result.stderr and "did you mean 'advance'" in result.stderr
    typo.write_text(hop + "expect:\n  - {metric: outcome, equals: hoped}\n")
    result = CliRunner().invoke(main, ["validate", str(typo)])
    assert result.exit_code == 2 and "did you mean 'hopped'" in result.stderr


def test_counts_include_zero_and_sub_keys_are_checked(tmp_path):
    from click.testing import CliRunner

    from twolink.cli import main

    slide = ("name: slide\ninitial: {on_orbit: true}\ncontroller: {type: regulator, orbit: {amplitude: 0.15}}\n"
             "simulation: {t_final: 1.0}\noutputs: {recording: false, report: false}\n")
    spec = tmp_path / "slide.yaml"
    spec.write_text(slide + "expect:\n  - {metric: event_counts.liftoff, max: 0}\n")
    assert CliRunner().invoke(main, ["run", str(spec), "--out", str(tmp_path / "o")]).exit_code == 0
    spec.write_text(slide + "expect:\n  - {metric: event_counts.tuchdown, max: 0}\n")
    result = CliRunner().invoke(main, ["validate", str(spec)])
    assert result.exit_code == 2 and "did you mean 'event_counts.touchdown'" in result.stderr


def test_hop_metrics_do_not_count_the_start_in_the_air_as_a_takeoff():
    """A hop run dropped from 0.3 m: its first take-off is the excited one after the rest, not t = 0."""
    from test_gait import EQ, P, gait_controller

    from twolink.experiment.metrics import hop_metrics
    from twolink.sim.hybrid import SimulationOptions, simulate

    ctrl = gait_controller(rest_time=0.5)
    start = EQ.state()
    start[1] = 0.3
    tr = simulate(P, ctrl, start, SimulationOptions(t_final=2.6, max_step=0.01))
    m = hop_metrics(tr, P, ctrl, EQ)
    assert tr.events[0].mode_before is None and tr.events[0].t == 0.0
    assert m["takeoff_time"] == ctrl.plans[0].t_takeoff > tr.events[1].t + 0.5  # after the drop's rest
    assert m["takeoff_from"] in ("stance", "slide") and m["n"] == 1


def test_gait_and_start_outcomes_are_known_outcomes():
    from twolink.control.hop import HOPS_COMPLETED
    from twolink.experiment.metrics import SIMULATION_OUTCOMES

    assert {"thrown_off", HOPS_COMPLETED} <= SIMULATION_OUTCOMES


def test_a_hop_that_starts_in_the_air_has_its_tracking_metrics_up_to_its_take_off() -> None:
    """experiments/hop-drop.yaml drops first: the metrics of the excitation's tracking run up to
    the take-off from the ground, not to the first flight row (the drop), where they were empty."""
    import twolink

    r = twolink.run("experiments/hop-drop.yaml")
    m = r.metrics
    assert r.events[1]["kind"] == "touchdown" and m["takeoff_time"] > 2.0
    assert m["tracking_window_end"] == m["takeoff_time"]  # the ground row at the take-off
    assert m["takeoff_tracking_error"] is not None and 0.0 <= m["takeoff_tracking_error"] < 1.0
    assert m["max_tracking_error_theta1"] is not None


def _hop_metrics(spec_file: str, overrides: list[str]) -> dict:
    from twolink.experiment.build import build
    from twolink.experiment.loader import load_spec
    from twolink.experiment.metrics import simulate_metrics
    from twolink.sim.hybrid import simulate

    spec = load_spec(spec_file, overrides)
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    return simulate_metrics(spec, setup, traj)[0]


def test_an_excitation_scheduled_after_the_end_of_the_run_did_not_start() -> None:
    m = _hop_metrics("experiments/hop-drop.yaml", ["simulation.t_final=1.5"])
    assert m["excitation_start"] is None and m.get("takeoff_time") is None
    assert _hop_metrics("experiments/hop.yaml", [])["excitation_start"] == 0.0


def test_a_run_that_takes_off_at_its_start_has_no_tracking_window() -> None:
    """Started at hop.yaml's own take-off state (in the air, rising): nothing was excited on the
    ground before that take-off, so there are no tracking metrics (not the recovery's)."""
    s = _hop_metrics("experiments/hop.yaml", [])["takeoff_state"]
    start = dict(zip(("x", "y", "theta1", "theta2", "dx", "dy", "dtheta1", "dtheta2"), s))
    start["y"], start["dy"] = 0.0, 0.01  # at ground level, rising: in flight
    m = _hop_metrics("experiments/hop.yaml", ["initial={" + ", ".join(f"{k}: {v!r}" for k, v in start.items()) + "}"])
    assert m["hops"] == 1 and m.get("takeoff_time") is None
    assert "tracking_window_end" not in m and m.get("max_tracking_error_theta1") is None


def test_a_take_off_at_a_rests_end_has_no_take_off_tracking_error() -> None:
    """hop-drop with the paper's excitation: the foot is thrown off at the rest's end, a law change
    with no ground-side row at the take-off; the row before it is the rest law's, whose small error
    said the take-off state was close to the desired one."""
    m = _hop_metrics("experiments/hop-drop.yaml", ["controller.excitation_time=0"])
    assert m["takeoff_time"] == pytest.approx(m["excitation_start"], abs=1e-9)
    assert m["takeoff_tracking_error"] is None
