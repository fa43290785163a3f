"""The continuous gait with ``rejoin: predictive``: at each landing the next cycle is simulated
from each of 36 orbit phases and the one landing nearest the first landing is taken."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twolink.control.hop import PREDICTIVE_RATE_SCALE, landing_distance
from twolink.experiment.build import BuildError, build
from twolink.experiment.kinds.gait import KIND as GAIT
from twolink.experiment.loader import load_spec
from twolink.sim.hybrid import simulate

CONTINUOUS = "experiments/gait-continuous.yaml"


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
