"""Bounded resources at the simulator level (issue 8, items 1-2).

* Output memory grows with the simulated time reached, not with t_final: a drop that falls
  after 0.4 s with t_final = 1e7 s (which used to allocate a 2e9-sample output grid, 16 GB)
  stays within a few MB.
* A work budget ends a run that would not finish with outcome ``budget_exceeded``, the time
  reached and the partial trajectory, on both integrators and at the same point.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from twolink.control.base import ConstantTorque, ZeroTorque
from twolink.model.parameters import RobotParameters
from twolink.model.state import make_state
from twolink.sim.hybrid import SimulationOptions, running_options, simulate

P = RobotParameters()
DROP = make_state(y=0.3, theta1=0.81, theta2=1.02)
#: The issue's runaway case: 1e6 N m on the joint spins it up without end.
RUNAWAY = (ConstantTorque(1e6), make_state(y=0.5, theta1=0.3, theta2=2.5))


@pytest.mark.parametrize("method", ["compiled", "RK45"])
def test_output_memory_grows_with_time_reached(method):
    tracemalloc.start()
    try:
        traj = simulate(P, ZeroTorque(), DROP, SimulationOptions(t_final=1e7, method=method))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert traj.outcome == "fell" and traj.t[-1] < 1.0
    assert len(traj) < 500
    assert peak < 20e6  # bytes; the up-front grid of t_final * sample_rate samples was 16e9


@pytest.mark.parametrize("method", ["compiled", "RK45"])
def test_rhs_budget_ends_the_run(method):
    ctrl, s0 = RUNAWAY
    traj = simulate(P, ctrl, s0, SimulationOptions(t_final=2.0, method=method, max_rhs_evals=30_000))
    assert traj.outcome == "budget_exceeded"
    assert "max_rhs_evals = 30000" in traj.message and "t = " in traj.message
    end = traj.events[-1]
    assert end.kind == "budget_exceeded" and end.mode_after is None
    assert 0.0 < end.t < 2.0 and traj.t[-1] <= end.t
    assert len(traj) > 1 and np.isfinite(traj.state).all()


def test_budget_stops_both_integrators_at_the_same_point():
    ctrl, s0 = RUNAWAY
    ends = [simulate(P, ctrl, s0, SimulationOptions(t_final=2.0, method=m, max_rhs_evals=30_000)).events[-1]
            for m in ("compiled", "RK45")]
    assert ends[0].t == pytest.approx(ends[1].t, abs=1e-8)
    np.testing.assert_allclose(ends[0].state, ends[1].state, rtol=1e-7, atol=1e-7)


@pytest.mark.timeout(60)  # a hang guard (the case ran past 120 s)
def test_default_budget_bounds_the_runaway_run():
    """The issue's case ran past 120 s; the default budget of evaluations ends the compiled run."""
    ctrl, s0 = RUNAWAY
    opts = SimulationOptions(t_final=2.0)
    assert opts.max_rhs_evals == 2_000_000
    traj = simulate(P, ctrl, s0, opts)
    assert traj.outcome == "budget_exceeded" and traj.t[-1] < 2.0
    assert "max_rhs_evals = 2000000" in traj.message  # the evaluation count ended it (about 2 s here)


@pytest.mark.timeout(30)  # a hang guard: a wall budget that does not stop the run would hang here
@pytest.mark.parametrize("method", ["compiled", "RK45"])
def test_step_and_wall_budgets(method):
    ctrl, s0 = RUNAWAY
    by_steps = simulate(P, ctrl, s0, SimulationOptions(t_final=2.0, method=method, max_steps=50))
    assert by_steps.outcome == "budget_exceeded" and "max_steps = 50" in by_steps.message
    by_wall = simulate(P, ctrl, s0, SimulationOptions(t_final=2.0, method=method, max_wall_time=0.2))
    assert by_wall.outcome == "budget_exceeded" and "max_wall_time = 0.2 s" in by_wall.message


def test_a_run_within_budget_is_unaffected():
    a = simulate(P, ZeroTorque(), DROP, SimulationOptions(t_final=1.0))
    b = simulate(P, ZeroTorque(), DROP, SimulationOptions(t_final=1.0, max_rhs_evals=10**9, max_steps=10**9,
                                                          max_wall_time=1e6))
    assert a.outcome == b.outcome == "fell"
    np.testing.assert_array_equal(a.state, b.state)


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="method must be one of"):
        SimulationOptions(t_final=1.0, method="Euler")


class _Nesting:
    """Zero torque; at the start of its run it simulates ``RUNAWAY`` with ``nested_options``, as a
    controller that predicts (the predictive rejoin) does from inside the run."""

    def __init__(self, nested_options: SimulationOptions):
        self.nested_options = nested_options
        self.nested: list = []
        self.seen: list = []

    def __call__(self, t, state, mode):
        return 0.0

    def on_transition(self, t, state, before, after):
        if before is None:
            self.seen.append(running_options())
            ctrl, s0 = RUNAWAY
            self.nested.append(simulate(P, ctrl, s0, self.nested_options))


@pytest.mark.parametrize("method", ["compiled", "RK45"])
def test_a_nested_simulation_counts_against_the_enclosing_runs_budget(method):
    """The drop alone needs far fewer than 30 000 evaluations and falls; the runaway run its controller
    starts may use 200 000 by its own options, but only what is left of the drop's 30 000: it stops there,
    its work is the drop's too, and the drop then ends ``budget_exceeded`` as any run over budget does."""
    outer = SimulationOptions(t_final=1.0, method=method, max_rhs_evals=30_000)
    assert simulate(P, ZeroTorque(), DROP, outer).outcome == "fell"
    nesting = _Nesting(SimulationOptions(t_final=2.0, method=method, max_rhs_evals=200_000))
    traj = simulate(P, nesting, DROP, outer)
    (inner,) = nesting.nested
    assert inner.outcome == "budget_exceeded"
    assert "(max_rhs_evals = 200000, what the enclosing run had left: 30000)" in inner.message
    assert traj.outcome == "budget_exceeded" and "max_rhs_evals = 30000)" in traj.message
    end = traj.events[-1]
    assert end.kind == "budget_exceeded" and end.mode_after is None and 0.0 < end.t < 0.05  # its first step
    assert nesting.seen == [outer] and running_options() is None  # the run's options, only while it runs
