"""The continuous gait with ``rejoin: predictive``: at each landing the next cycle is simulated
from each of 36 orbit phases and the one landing nearest the first landing is taken."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from twolink.control.hop import PREDICTIVE_CYCLE_TIME, PREDICTIVE_RATE_SCALE, landing_distance
from twolink.experiment.build import BuildError, build
from twolink.experiment.kinds.gait import KIND as GAIT
from twolink.experiment.loader import load_spec
from twolink.sim import hybrid
from twolink.sim.hybrid import simulate

CONTINUOUS = "experiments/gait-continuous.yaml"
PREDICTIVE = "experiments/gait-predictive.yaml"


def _gait(rejoin: str, hops: int):
    spec = load_spec(CONTINUOUS, [f"controller.gait.hops={hops}", f"controller.gait.rejoin={rejoin}",
                                  f"simulation.t_final={hops + 2.0}", "return_map.enabled=false"])
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    return setup.controller, traj


@pytest.fixture(scope="module")
def predictive():
    return _gait("predictive", 5)


def test_the_predictive_rejoin_keeps_the_continuous_gait_going(predictive) -> None:
    """Five hops without a rest, where the fixed phase of gait-continuous.yaml fails at the fourth."""
    ctrl, traj = predictive
    assert traj.outcome == "completed" and len(ctrl.landings) == 5
    assert len(ctrl.rejoin_phases) == 4
    assert all(math.isclose(p / (2 * math.pi) * 36, round(p / (2 * math.pi) * 36), abs_tol=1e-9) for p in ctrl.rejoin_phases)
    fixed, ftraj = _gait("4.2", 5)
    assert ftraj.outcome == "no_drift_cancellation" and len(fixed.landings) == 3


def test_each_predicted_landing_is_the_landing_that_happens(predictive) -> None:
    """The prediction is the run's own simulation of the next cycle: the post-impact state at each
    landing equals the one predicted for the chosen phase at the landing before."""
    ctrl, traj = predictive
    post = [traj.state[np.nonzero(traj.t == t)[0][-1]] for t in ctrl.landings]
    for k, phase in enumerate(ctrl.rejoin_phases[:-1]):  # the last landing's cycle is the run's end
        predicted = ctrl._predicted_landing(ctrl.landings[k], post[k], phase)
        np.testing.assert_allclose(predicted[2:], post[k + 1][2:], rtol=0, atol=1e-8)


def test_the_landing_distance_counts_whole_turns_as_none() -> None:
    a = np.array([0.0, 0.0, 0.3, 1.2, 0.1, -0.2, 2.0, -4.0])
    b = a.copy()
    b[2] += 2 * math.pi
    b[3] -= 4 * math.pi
    assert landing_distance(a, b) == pytest.approx(0.0, abs=1e-12)
    b[6] += PREDICTIVE_RATE_SCALE
    b[4] += 1.0
    assert landing_distance(a, b) == pytest.approx(math.sqrt(2.0))


def test_the_return_map_is_refused_with_a_predictive_rejoin() -> None:
    spec = load_spec(CONTINUOUS, ["controller.gait.rejoin=predictive"])
    with pytest.raises(BuildError, match="return_map"):
        GAIT.check(spec)


def test_the_predictions_count_against_the_runs_budget() -> None:
    """Two hops with a budget of 20 000 evaluations: the run itself needs about 7 500, its 36 predictions
    at the first landing about 135 000 more. They count against the run's budget (as simulations nested
    in it), so the predictions stop where it is spent and the run ends ``budget_exceeded`` right after
    the first landing, as a run over budget does, instead of predicting unbounded and completing."""
    spec = load_spec(PREDICTIVE, ["controller.gait.hops=2", "simulation.t_final=3", "simulation.max_rhs_evals=20000"])
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    ctrl = setup.controller
    assert traj.outcome == "budget_exceeded" and "max_rhs_evals = 20000)" in traj.message
    assert len(ctrl.landings) == 1 and len(ctrl.rejoin_phases) == 1
    end = traj.events[-1]
    assert end.kind == "budget_exceeded" and end.mode_after is None
    assert ctrl.landings[0] < end.t < ctrl.landings[0] + 0.05 and traj.t[-1] <= end.t
    within = simulate(setup.params, ctrl, setup.initial_state, replace(setup.options, max_rhs_evals=200_000))
    assert within.outcome == "completed" and len(ctrl.landings) == 2  # the budget was all that stopped it


class _Predicted(Exception):
    """Raised by the spy at the first prediction, which it records (the run need not go on)."""


def test_the_predictions_take_the_runs_simulation_options(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each prediction runs with the spec's options (method, tolerances, max_step, sample rate, budget),
    only its end time being its own: t + PREDICTIVE_CYCLE_TIME from the landing at t."""
    spec = load_spec(PREDICTIVE, ["controller.gait.hops=2", "simulation.t_final=2", "simulation.method=RK45",
                                  "simulation.rtol=1e-8", "simulation.atol=1e-9", "simulation.max_step=0.02",
                                  "simulation.sample_rate=100", "simulation.max_rhs_evals=1500000"])
    setup = build(spec)
    seen = []

    def spy(p, controller, state, options, t0=0.0, **kw):
        seen.append((options, t0))
        raise _Predicted

    run = hybrid.simulate
    monkeypatch.setattr(hybrid, "simulate", spy)  # the predictions look the simulator up when they run
    with pytest.raises(_Predicted):
        run(setup.params, setup.controller, setup.initial_state, setup.options)
    ((options, t0),) = seen
    assert t0 == pytest.approx(setup.controller.landings[0])
    assert options == replace(setup.options, t_final=t0 + PREDICTIVE_CYCLE_TIME)
    assert (options.method, options.rtol, options.atol, options.max_step, options.sample_rate,
            options.max_rhs_evals) == ("RK45", 1e-8, 1e-9, 0.02, 100.0, 1_500_000)
    assert hybrid.running_options() is None  # the run is over (it raised)
