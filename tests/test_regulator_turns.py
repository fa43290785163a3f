"""The stance regulator's angle errors: whole turns fixed when a law takes over, then continuous.

A wrapped error jumps by 2 pi where it passes +-pi, and the torque by 2 pi |k| (about 2000 N m
with the paper's poles): the regulator keeps its errors continuous while it acts instead
(`twolink.control.stance.StanceRegulator`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import twolink
from twolink.control.stance import StanceRegulator, design_regulator
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode

P = RobotParameters()
PHI = math.pi - 0.5
TURN = 2 * math.pi


def _regulator() -> StanceRegulator:
    eq = equilibrium(P, PHI)
    return StanceRegulator(P, design_regulator(P, eq, [-5.0] * 4), make_orbit(P, PHI, 0.4, 1.3))


def _state_with_errors(reg: StanceRegulator, t: float, e1: float, e2: float) -> np.ndarray:
    w = reg.w(t)
    return np.array([0.0, 0.0, w[0] + e1, w[1] + e2, 0.0, 0.0, w[2], w[3]])


@pytest.mark.parametrize("turns", [(0, 0), (1, -1), (-2, 3)])
def test_take_over_starts_the_errors_in_minus_pi_to_pi(turns: tuple[int, int]) -> None:
    reg = _regulator()
    e = np.array([0.3, -2.9])
    reg.take_over(0.4, _state_with_errors(reg, 0.4, *(e + TURN * np.array(turns))))
    np.testing.assert_allclose(reg.angle_offset, TURN * np.array(turns), rtol=0, atol=1e-12)


def test_the_torque_is_continuous_where_an_error_passes_pi() -> None:
    reg = _regulator()
    t = 0.25
    reg.take_over(t, _state_with_errors(reg, t, 0.1, 3.0))
    eps = 1e-6
    below, above = (reg(t, _state_with_errors(reg, t, 0.1, math.pi + s), Mode.STANCE) for s in (-eps, eps))
    k2 = abs(reg.design.k[1])
    assert k2 * TURN > 1000.0  # what a wrapped error would make the torque jump by [N m]
    assert abs(above - below) < 1e-2  # (u is smooth in x: a 2e-6 rad step moves it by ~1e-3 N m)
    # and the error goes on past pi: a whole turn further on, the torque is 2 pi k2 away
    turned = reg(t, _state_with_errors(reg, t, 0.1, math.pi - eps + TURN), Mode.STANCE)
    assert turned - below == pytest.approx(reg.design.k[1] * TURN, rel=1e-9)


def test_the_compiled_law_uses_the_same_turns() -> None:
    from twolink.sim.controller import LAW_OUT_SIZE

    reg = _regulator()
    reg.take_over(0.0, _state_with_errors(reg, 0.0, 0.2 - TURN, -0.4 + 2 * TURN))
    kernel, lp = reg.compiled_law(Mode.STANCE)
    for e2 in (-0.4, math.pi + 0.2, -math.pi - 0.3):  # on the branch taken over, past +pi and past -pi
        s = _state_with_errors(reg, 0.3, 0.2 - TURN, e2 + 2 * TURN)
        u = kernel(P.array, lp, 0.3, s, np.empty(LAW_OUT_SIZE))
        assert u == pytest.approx(reg(0.3, s, Mode.STANCE), rel=1e-12, abs=1e-9)


def test_compiled_law_before_take_over_is_refused() -> None:
    with pytest.raises(RuntimeError, match="take_over"):
        _regulator().compiled_law(Mode.STANCE)


def test_an_error_passing_pi_mid_run_does_not_kick_the_foot_off() -> None:
    """From a fast start far from the orbit the theta2 error grows past pi while the foot slides.
    A wrapped error made the torque jump to about -1900 N m there and the foot left the ground
    under Fy = 1700 N; with the error followed on, the torque stays small and the foot lifts off
    only when the ground force has fallen to zero on its own."""
    r = twolink.run("experiments/hop.yaml", overrides=[
        "initial={theta1: 0.735, theta2: 0.9, dtheta1: -0.27, dtheta2: 5.3}",
        "controller.orbit={amplitude: 0.42, phase: 2.68}"])
    t = np.asarray(r.trajectory.column("t"))
    u = np.asarray(r.trajectory.column("u"))
    e2 = np.asarray(r.trajectory.column("theta2")) - np.asarray(r.trajectory.column("theta2_ref"))
    liftoff = next(e for e in r.events if e["kind"] == "liftoff")
    mode = np.asarray(r.trajectory.column("mode").to_pylist())
    before = (t <= liftoff["t"]) & (mode != "flight")
    assert e2[before].max() > math.pi  # the error did pass pi on the ground
    near_pi = before & (np.abs(e2 - math.pi) < 0.2)
    assert np.abs(u[near_pi]).max() < 50.0
    fy = np.asarray(r.trajectory.column("Fy"))[before]
    assert fy[-1] == pytest.approx(0.0, abs=1e-6)


def test_after_a_hop_the_recovery_takes_over_a_turn_away() -> None:
    """The paper's hop turns theta1 by +2 pi and theta2 by -2 pi: the regulator that returns the
    robot to the equilibrium takes those turns off its errors."""
    from twolink.experiment.build import build
    from twolink.experiment.loader import load_spec
    from twolink.sim.hybrid import simulate

    setup = build(load_spec("experiments/hop.yaml"))
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    assert traj.outcome == "completed" and len(setup.controller.landings) == 1
    np.testing.assert_allclose(setup.controller.stance.angle_offset, [TURN, -TURN], rtol=0, atol=1e-12)


def test_the_simulator_starts_a_run_with_on_start_before_the_first_torque() -> None:
    from twolink.sim.hybrid import SimulationOptions, simulate

    calls = []

    class Probe:
        def on_start(self, t, state):
            calls.append(("on_start", t, float(state[3])))

        def on_transition(self, t, state, before, after):
            calls.append(("on_transition", t, before))

        def __call__(self, t, state, mode):
            calls.append(("torque", t))
            return 0.0

    eq = equilibrium(P, PHI)
    simulate(P, Probe(), eq.state(), SimulationOptions(t_final=0.01, method="RK45"))
    assert calls[0] == ("on_start", 0.0, eq.theta2)
    assert calls[1][0] == "torque" and ("on_transition", 0.0, None) in calls


def test_a_regulator_reused_for_a_second_run_takes_over_at_its_start() -> None:
    """Its turns from the first run (taken over a turn away) are not used for the second."""
    from twolink.sim.hybrid import SimulationOptions, simulate

    reg = _regulator()
    options = SimulationOptions(t_final=0.2, max_step=0.01)
    start = equilibrium(P, PHI).state()
    turned = start.copy()
    turned[3] += TURN  # (with this turn left over, the second run's first torque would be -1835 N m: a lift-off)
    first = simulate(P, reg, turned, options)
    assert reg.angle_offset[1] == pytest.approx(TURN)
    second = simulate(P, reg, start, options)
    assert reg.angle_offset[1] == 0.0
    assert [e.kind for e in first.events] == [e.kind for e in second.events]
    np.testing.assert_allclose(first.state[:, 3] - TURN, second.state[:, 3], rtol=0, atol=1e-9)


def test_a_hop_controller_reused_for_a_second_run_hops_again() -> None:
    """hop.yaml twice with one controller: the second run starts from the excitation, not from
    the last run's recovery law and its turns (it was thrown off at t = 0)."""
    from twolink.experiment.build import build
    from twolink.experiment.loader import load_spec
    from twolink.sim.hybrid import simulate

    setup = build(load_spec("experiments/hop.yaml"))
    runs = [simulate(setup.params, setup.controller, setup.initial_state, setup.options) for _ in range(2)]
    assert [e.kind for e in runs[0].events] == [e.kind for e in runs[1].events]
    np.testing.assert_array_equal(runs[0].state, runs[1].state)
    assert len(setup.controller.landings) == 1


def test_a_standalone_regulator_takes_over_again_at_a_landing() -> None:
    """controller.type regulator from a start in the air with the leg spinning: the flight turns
    the leg (theta1 by -1, theta2 by +3 turns); at the landing the regulator takes its angle errors
    on the new branch (they were -2 pi and 19 rad before it did). Its torque there is still large,
    from the rate errors of the spinning leg (the robot then falls)."""
    r = twolink.run("experiments/slide.yaml", overrides=[
        "controller.orbit={amplitude: 0.54, phase: 2.7, allow_under_ground: true}",
        "initial={y: 1.0, theta1: 0.8, theta2: 1.0, dtheta2: 12}", "simulation.t_final=3"])
    td = next(e for e in r.events if e["kind"] == "touchdown")
    t = np.asarray(r.trajectory.column("t"))
    i = int(np.searchsorted(t, td["t"], side="right")) - 1  # the post-impact row
    assert r.trajectory.column("mode")[i].as_py() != "flight"
    e = np.array([np.asarray(r.trajectory.column(f"theta{k}"))[i] - np.asarray(r.trajectory.column(f"theta{k}_ref"))[i]
                  for k in (1, 2)])
    assert np.all(np.abs(e) < math.pi)
    before = np.array([np.asarray(r.trajectory.column(f"theta{k}"))[i - 1]
                       - np.asarray(r.trajectory.column(f"theta{k}_ref"))[i - 1] for k in (1, 2)])
    assert np.abs(before).max() > 3 * math.pi  # the flight's error, on the start's branch


def test_on_start_comes_before_a_start_below_the_ground_ends_the_run() -> None:
    from twolink.sim.hybrid import SimulationOptions, simulate

    calls = []

    class Probe:
        def on_start(self, t, state):
            calls.append("on_start")

        def __call__(self, t, state, mode):
            return 0.0

    sunk = equilibrium(P, PHI).state()
    sunk[3] = 5.0  # the tip 0.32 m under the ground
    tr = simulate(P, Probe(), sunk, SimulationOptions(t_final=0.1))
    assert tr.outcome == "fell" and calls == ["on_start"]

