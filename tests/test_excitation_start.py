"""``controller.excitation_time``: an excitation's reference starts at the state where it takes over.

With the paper's excitation (``excitation_time`` 0) the reference is the orbit of Eqs. 1-4 from
the moment the regulator takes over, so away from the orbit the error term k (x - w) makes the
torque jump there. With ``excitation_time`` = tau > 0 the reference is w = orbit + d, the offset d
decaying critically damped from the state's offset at the take-over (`Approach` to an orbit):
the error starts at 0 and the torque at alpha(x0).

The drop of `DROP` (hop.yaml dropped from 2 cm, orbit phase 0) lands, rests 2 s at the
equilibrium and is then excited: with the paper's excitation the torque jumps by 151 N m at the
rest's end and lifts the foot at once with the centre of mass falling (``com_not_rising``);
with tau = 0.2 s the torque is continuous (it changes by 0.2 N m, the rest's own residual
error term), the foot stays on the ground, slides, and takes off a second later, where Eq. 6
has no solution: this orbit at this phase does not hop from a smooth start either. Measured
over tau: 0.05 s takes off at 3.05 s (``eq6_no_solution``), 0.1 s at 3.04 s
(``no_clear_leg_motion``), 0.4 s not before t_final = 4 s (at 4.53 s, ``eq6_no_solution``, with
t_final = 6 s).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import twolink
from twolink.cli import main
from twolink.control.tracker import ComputedTorque
from twolink.control.hop import HopController
from twolink.control.return_map import one_cycle_controller
from twolink.control.stance import Approach, StanceRegulator, alpha, design_regulator, pinned_state
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.experiment.build import build
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import simulate

P = RobotParameters()
PHI = math.pi - 0.5
ROOT = Path(__file__).resolve().parent.parent
HOP = ROOT / "experiments" / "hop.yaml"
#: hop.yaml dropped from 2 cm with the orbit's phase 0: it lands, rests 2 s, then is excited.
DROP = ["initial={equilibrium: true, y: 0.02}", "controller.orbit.phase=0"]


def _orbit():
    return make_orbit(P, PHI, 0.54, 0.0, allow_under_ground=True)


# --------------------------------------------------------------------------- the reference


def test_approach_to_an_orbit_starts_at_the_state_and_settles_on_the_orbit_critically_damped():
    orbit, tau, t0, t_ref0 = _orbit(), 0.2, 1.3, 0.4
    start = orbit.state(t0 - t_ref0) + np.array([-0.5, 1.1, 0.8, -2.0])
    ref = Approach(orbit, t0, start, tau, t_ref0)
    assert ref.state(t0) == pytest.approx(start, abs=1e-14)
    h = 1e-5
    for t in (t0 + 0.05, t0 + 0.3, t0 + 0.9):
        w, wp, wm = ref.state(t), ref.state(t + h), ref.state(t - h)
        # the rates are the derivatives of the angles
        assert (wp[:2] - wm[:2]) / (2 * h) == pytest.approx(w[2:], rel=1e-7, abs=1e-7)
        # the offset from the orbit obeys d'' + (2 / tau) d' + d / tau^2 = 0 (critical damping, time constant tau)
        d = w - orbit.state(t - t_ref0)
        dp, dm = wp - orbit.state(t + h - t_ref0), wm - orbit.state(t - h - t_ref0)
        ddd = (dp[2:] - dm[2:]) / (2 * h)
        assert ddd + 2 / tau * d[2:] + d[:2] / tau**2 == pytest.approx(np.zeros(2), abs=1e-5)
    # after 40 tau the offset is (d0 + (dd0 + d0 / tau) 40 tau) e^-40, below 1e-14
    assert ref.state(t0 + 40 * tau) == pytest.approx(orbit.state(t0 + 40 * tau - t_ref0), abs=1e-14)
    assert ref.equilibrium is orbit.equilibrium


def test_an_approach_to_the_equilibrium_is_unchanged():
    """The soft recovery's reference (recovery_time): e(t) written out as before the generalisation."""
    eq = equilibrium(P, PHI)
    start, t0, tau = np.array([eq.theta1 - 0.3, eq.theta2 + 0.7, 0.2, -0.6]), 1.0, 0.1
    ref = Approach(eq, t0, start, tau)
    for t in (0.5, 1.0, 1.07, 1.4):
        r = max(t - t0, 0.0)
        e0, de0 = start[:2] - [eq.theta1, eq.theta2], start[2:]
        b = de0 + e0 / tau
        e = (e0 + b * r) * math.exp(-r / tau)
        de = (b - (e0 + b * r) / tau) * math.exp(-r / tau)
        assert np.array_equal(ref.state(t), np.r_[eq.theta1 + e[0], eq.theta2 + e[1], de])


def test_the_regulator_with_an_entry_time_starts_with_zero_error_on_its_branch():
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = _orbit()
    plain = StanceRegulator(P, design, orbit, t_ref0=0.3)
    smooth = StanceRegulator(P, design, orbit, t_ref0=0.3, entry_time=0.2)
    s = eq.state()
    s[3] -= 2 * math.pi  # a turn of theta2 (as after a hop): the error is taken on its own branch
    s[6:8] = [0.4, -1.0]
    t0 = 2.0
    for reg in (plain, smooth):
        reg.take_over(t0, s)
    assert np.array_equal(smooth.angle_offset, plain.angle_offset) and plain.angle_offset[1] == -2 * math.pi
    x0 = pinned_state(s)
    a0 = alpha(P, x0)
    assert smooth(t0, s, Mode.STANCE) == pytest.approx(a0, abs=1e-9)
    assert abs(plain(t0, s, Mode.STANCE) - a0) > 100.0  # the paper's excitation: k (x0 - w(t0)) [N m]
    w = smooth.w(t0)
    assert np.r_[w[:2] + smooth.angle_offset, w[2:]] == pytest.approx(x0, abs=1e-14)
    assert smooth.w(t0 + 40 * 0.2) == pytest.approx(plain.w(t0 + 40 * 0.2), abs=1e-13)  # then on the orbit
    # a later take-over starts afresh at its own state; release forgets the entry
    s2 = eq.state()
    smooth.take_over(3.0, s2)
    assert smooth.entry.t0 == 3.0 and smooth(3.0, s2, Mode.STANCE) == pytest.approx(alpha(P, pinned_state(s2)),
                                                                                   abs=1e-9)
    smooth.release()
    assert smooth.entry is None and smooth.angle_offset is None


def test_bad_entry_and_excitation_times_are_refused():
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="entry_time"):
            StanceRegulator(P, design, eq, entry_time=bad)
        with pytest.raises(ValueError, match="excitation_time"):
            HopController(StanceRegulator(P, design, _orbit()), StanceRegulator(P, design, eq), ComputedTorque(),
                          excitation_time=bad)
    with pytest.raises(ValueError, match="Approach"):
        StanceRegulator(P, design, Approach(eq, 0.0, eq.state()[[2, 3, 6, 7]], 0.1), entry_time=0.1)


# --------------------------------------------------------------------------- the drop, rest and excitation


def _drop_run(excitation_time: float):
    """The drop example with the torque of the rest's last law and of the excitation at the rest's end."""
    setup = build(twolink.load_spec(HOP, [*DROP, f"controller.excitation_time={excitation_time}"]))
    hop = setup.controller
    seen = {}
    real = hop.on_law_change

    def on_law_change(t, state):
        before = hop.stance_at(t)(t, state, Mode.STANCE)  # the rest's law still acts at its end
        real(t, state)
        seen.update(t=t, state=state.copy(), before=before, after=hop.stance_at(t)(t, state, Mode.STANCE),
                    law=hop.stance_at(t))

    hop.on_law_change = on_law_change
    return setup, simulate(setup.params, hop, setup.initial_state, setup.options), seen


@pytest.fixture(scope="module")
def drop_runs():
    return {tau: _drop_run(tau) for tau in (0.0, 0.2)}


def test_the_torque_is_continuous_where_a_smooth_excitation_takes_over(drop_runs):
    (_, _, paper), (setup, _, smooth) = drop_runs[0.0], drop_runs[0.2]
    t_go = setup.controller.law_changes[0]
    assert paper["t"] == smooth["t"] == t_go == pytest.approx(2.0639, abs=1e-4)  # landing + rest_time
    assert abs(paper["after"] - paper["before"]) > 100.0
    # the smooth excitation starts at u = alpha(x0) + 0; the rest's law leaves only its own residual
    # error k (x0 - equilibrium), two seconds after the landing with poles at -5 1/s
    x0 = pinned_state(smooth["state"])
    assert smooth["after"] == pytest.approx(alpha(setup.params, x0), abs=1e-9)
    eq = setup.equilibrium
    residual = float(setup.design.k @ (x0 - [eq.theta1, eq.theta2, 0.0, 0.0]))
    assert smooth["after"] - smooth["before"] == pytest.approx(-residual, abs=1e-9)
    assert abs(smooth["after"] - smooth["before"]) < 0.5
    assert isinstance(smooth["law"].entry, Approach) and smooth["law"].entry.t0 == t_go
    assert paper["law"].entry is None


def test_the_paper_excitation_throws_the_foot_off_and_the_smooth_one_does_not(drop_runs):
    setup0, paper, _ = drop_runs[0.0]
    t_go = setup0.controller.law_changes[0]
    assert (paper.outcome, paper.reason) == ("no_drift_cancellation", "com_not_rising")
    assert paper.events[-1].kind == "liftoff" and paper.events[-1].t == t_go

    setup, smooth, _ = drop_runs[0.2]
    after = [e for e in smooth.events if e.t > t_go]
    assert after[0].kind == "cone_exit"  # the foot slides first, on the ground
    liftoffs = [e for e in after if e.kind == "liftoff"]
    assert len(liftoffs) == 1 and liftoffs[0].t == pytest.approx(3.0696, abs=1e-3)
    near = (smooth.t >= t_go) & (smooth.t <= t_go + 0.5)
    assert near.any() and all(m is not Mode.FLIGHT for m, n in zip(smooth.mode, near) if n)
    assert smooth.force[near, 1].min() > 0.0  # the ground pushes the foot up all along
    # the honest end: at that take-off Eq. 6 has no solution (the orbit at this phase does not hop from here)
    assert (smooth.outcome, smooth.reason) == ("no_drift_cancellation", "eq6_no_solution")


# --------------------------------------------------------------------------- other take-overs


def test_the_standing_start_and_the_continuous_rejoin_start_smoothly_too():
    """excitation_time applies to every excitation: the run's start and the continuous gait's rejoin."""
    spec = twolink.load_spec(HOP, ["controller.excitation_time=0.1", "simulation.t_final=1.1",
                                   "controller.gait={mode: continuous, hops: 2}"])
    setup = build(spec)
    hop = setup.controller
    rejoined = {}
    real = hop.on_touchdown

    def on_touchdown(t, state):
        real(t, state)
        if hop.landings and not rejoined:
            rejoined.update(t=t, u=hop(t, state, Mode.STANCE), alpha=alpha(setup.params, pinned_state(state)))

    hop.on_touchdown = on_touchdown
    tr = simulate(setup.params, hop, setup.initial_state, setup.options)
    assert tr.u[0] == pytest.approx(alpha(setup.params, pinned_state(setup.initial_state)), abs=1e-9)
    assert len(hop.landings) == 1 and rejoined["t"] == hop.landings[0]
    assert rejoined["u"] == pytest.approx(rejoined["alpha"], abs=1e-9)
    assert hop.stance.entry is not None and hop.stance.entry.t0 == hop.landings[0]
    # the paper's start: the error term at t = 0 [N m]
    paper = build(twolink.load_spec(HOP, ["simulation.t_final=0.01"]))
    u0 = paper.controller(0.0, paper.initial_state, Mode.STANCE)
    assert abs(u0 - alpha(P, pinned_state(paper.initial_state))) > 100.0


def test_excitation_time_reaches_the_controller_and_the_return_map():
    spec = twolink.load_spec(HOP, ["controller.excitation_time=0.25", "controller.gait={hops: 2}"])
    hop = build(spec).controller
    assert hop.excitation_time == 0.25
    assert one_cycle_controller(hop).excitation_time == 0.25
    assert hop._excitation(1.0).entry_time == 0.25


# --------------------------------------------------------------------------- the spec


def test_the_default_keeps_the_committed_spec_hash():
    """Specs that leave excitation_time at 0 hash as before the key existed: the committed reports match."""
    ref = "228c0c80faf4cc8b710f4e17c95ee2133d67b8b4bb421c9f68c64a12dab5fe2e"  # hop.yaml's before the key existed
    spec = twolink.load_spec(HOP)
    assert spec.controller.excitation_time == 0.0 and "excitation_time" in spec.resolved_dict()["controller"]
    assert spec.spec_hash() == twolink.load_spec(HOP, ["controller.excitation_time=0"]).spec_hash() == ref
    assert twolink.load_spec(HOP, ["controller.excitation_time=0.1"]).spec_hash() != ref


@pytest.mark.parametrize("value, problem", [("-0.1", "must be >= 0"), (".nan", "must be a finite number"),
                                            (".inf", "must be a finite number"), ("soon", "must be a number")])
def test_a_bad_excitation_time_is_one_line(value: str, problem: str):
    result = CliRunner().invoke(main, ["show", str(HOP), f"controller.excitation_time={value}"])
    assert result.exit_code == 2 and "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.excitation_time" in lines[0] and problem in lines[0], lines


def test_the_drop_experiment_is_thrown_off_with_the_paper_excitation():
    """experiments/hop-drop.yaml hops (its expectations, checked by batch); with excitation_time 0 the
    foot leaves the ground at the rest's end itself."""
    spec = twolink.load_spec(ROOT / "experiments" / "hop-drop.yaml", ["controller.excitation_time=0"])
    setup = build(spec)
    tr = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    t_go = setup.controller.law_changes[0]
    assert [e.kind for e in tr.events if e.t >= t_go] == ["liftoff"] and tr.events[-1].t == t_go
    assert tr.outcome == "no_drift_cancellation" and not setup.controller.landings
