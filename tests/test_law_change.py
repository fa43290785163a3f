"""A scheduled change of the torque law (the end of a gait's rest) ends an integration interval.

The torque jumps where the rest ends, so the right-hand side is discontinuous there: an
integrator must not step across it. The simulator asks the controller for the time
(``next_law_change``), integrates to it exactly, lets the law change (``on_law_change``) and
goes on from there; on both paths, so that the compiled integrator runs the rest phases (and a
return-map cycle, which starts with a rest) instead of falling back to the scipy reference.
"""

from __future__ import annotations

import inspect
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import twolink.sim.hybrid as hybrid
from twolink.control.return_map import LandingReturnMap, section_coordinates
from twolink.experiment.build import build
from twolink.experiment.loader import load_spec
from twolink.model.state import Mode
from twolink.sim.hybrid import simulate

GAIT = Path(__file__).resolve().parents[1] / "experiments" / "gait.yaml"
#: Two hops of the rest gait (landings near 1.0 s and 3.0 s; one rest, ending 1 s after the first).
OVERRIDES = ["controller.gait.hops=2", "simulation.t_final=5.5"]


def _spy(monkeypatch: pytest.MonkeyPatch) -> dict[str, list[tuple[float, float]]]:
    """(t0, t_stop) of every phase, per integrator (t_stop NaN: t_final)."""
    phases: dict[str, list[tuple[float, float]]] = {"_reference_phase": [], "_compiled_phase": []}
    for name in phases:
        real = getattr(hybrid, name)
        signature = inspect.signature(real)

        def spy(*args, _real=real, _name=name, _signature=signature, **kwargs):
            bound = _signature.bind(*args, **kwargs)
            bound.apply_defaults()
            stop = bound.arguments["t_stop"]
            phases[_name].append((float(bound.arguments["t0"]), np.nan if stop is None else float(stop)))
            return _real(*args, **kwargs)

        monkeypatch.setattr(hybrid, name, spy)
    return phases


@pytest.fixture(scope="module")
def gait_spec():
    return load_spec(GAIT, OVERRIDES)


@pytest.mark.parametrize("method", ["RK45", "compiled"])
def test_no_step_crosses_the_end_of_a_rest(gait_spec, method: str, monkeypatch) -> None:
    phases = _spy(monkeypatch)
    setup = build(gait_spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, replace(setup.options, method=method))
    assert traj.outcome == "completed" and len(setup.controller.landings) == 2
    changes = setup.controller.law_changes
    assert len(changes) == 1  # the last landing is followed by the recovery, not a rest
    ran = phases["_reference_phase" if method == "RK45" else "_compiled_phase"]
    for t_change in changes:
        # one phase ends exactly at the rest's end, the next starts there (no event is recorded)
        assert any(stop == t_change for _, stop in ran), (t_change, ran)
        assert any(t0 == t_change for t0, _ in ran), (t_change, ran)
        assert not any(e.t == t_change for e in traj.events)
    assert not np.any(traj.t == t_change)  # no row at the change (it is not an event): the sample grid
    if method == "compiled":
        assert phases["_reference_phase"] == []  # the rests ran compiled too (they fell back to RK45)


def test_torque_jumps_at_the_end_of_a_rest_and_nowhere_inside_a_step(gait_spec) -> None:
    """Just before the rest's end the recovery law acts, just after it the excitation: the jump the
    interval boundary is there for (the recovered robot is near the equilibrium, the orbit is not)."""
    setup = build(gait_spec)
    ctrl = setup.controller
    simulate(setup.params, ctrl, setup.initial_state, setup.options)
    t_change = ctrl.law_changes[0]
    recovering = build(gait_spec).controller
    trajectory = simulate(setup.params, recovering, setup.initial_state,
                          replace(setup.options, t_final=t_change))
    state = trajectory.state[-1]
    assert recovering.next_law_change() == t_change
    before = recovering(t_change, state, Mode.STANCE)
    recovering.on_law_change(t_change, state)
    assert recovering.next_law_change() is None
    after = recovering(t_change, state, Mode.STANCE)
    assert abs(after - before) > 1.0  # [N m]


def test_a_return_map_cycle_runs_compiled(gait_spec, monkeypatch) -> None:
    setup = build(gait_spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    rows = [int(np.nonzero(traj.t == t)[0][0]) for t in setup.controller.landings]  # pre-impact rows
    s = section_coordinates(traj.state[rows[0]])
    phases = _spy(monkeypatch)
    cycle = LandingReturnMap(setup.params, setup.controller, replace(setup.options, t_final=3.5))
    s_next, _, ctrl = cycle.cycle(s)
    assert phases["_reference_phase"] == [] and phases["_compiled_phase"]
    assert ctrl.law_changes and all(any(stop == t for _, stop in phases["_compiled_phase"]) for t in ctrl.law_changes)
    # the next landing is the gait's second: the same cycle from the same state (the cycle starts its clock
    # and its integrator afresh, so to the ~1e-7 of gait.yaml's return_map.tol note)
    np.testing.assert_allclose(s_next, section_coordinates(traj.state[rows[1]], near=s), rtol=0, atol=1e-6)


class _TorqueStep:
    """u = hold until t_switch, then u = torque [N m]: a law change scheduled the way a gait's rest is."""

    def __init__(self, hold: float, t_switch: float, torque: float) -> None:
        self.hold, self.t_switch, self.torque, self.switched = hold, t_switch, torque, False

    def __call__(self, t, state, mode) -> float:
        return self.torque if self.switched or t > self.t_switch else self.hold

    def next_law_change(self) -> float | None:
        return None if self.switched else self.t_switch

    def on_law_change(self, t, state) -> None:
        self.switched = t >= self.t_switch

    def compiled_law(self, mode):
        from twolink.control.laws import constant_law

        return constant_law(self.torque if self.switched else self.hold)


@pytest.mark.parametrize("method", ["RK45", "compiled"])
def test_a_torque_jump_that_breaks_the_contact_is_the_guard_that_fires_there(method: str) -> None:
    """Standing at the equilibrium (the torque that holds it), a step of -60 N m at 50 ms pushes the ground
    force out of the friction cone at once: the foot must start to slide exactly there (as a guard located inside a step across
    the jump would have had it), in the direction consistent with the new torque."""
    from twolink.control.zero_dynamics import equilibrium
    from twolink.model.contact import consistent_ground_mode, stance_dynamics
    from twolink.model.parameters import RobotParameters
    from twolink.sim.hybrid import SimulationOptions

    p = RobotParameters()
    start = equilibrium(p, np.pi - 0.5).state()
    dd2 = [stance_dynamics(p, start, u)[0][7] for u in (0.0, 1.0)]  # theta2'' is affine in u
    hold = -dd2[0] / (dd2[1] - dd2[0])
    ctrl = _TorqueStep(hold, 0.05, hold - 60.0)
    traj = simulate(p, ctrl, start, SimulationOptions(t_final=0.08, method=method))
    at = [e for e in traj.events if e.t == 0.05]
    assert len(at) == 1 and at[0].detail.get("law_change"), traj.events
    state = at[0].state
    expected = consistent_ground_mode(p, state, hold - 60.0)
    assert expected[0] is not Mode.STANCE  # the step does break the contact
    assert (at[0].mode_before, at[0].mode_after) == (Mode.STANCE, expected[0])
    assert traj.events[0].mode_after is Mode.STANCE and traj.t[0] == 0.0


class _Flipping:
    """A torque law changing every ``dt`` s between one the pinned foot's cone holds and one it does
    not: each change switches stance <-> slide (no compiled law: the reference path)."""

    def __init__(self, dt: float, strong: float):
        self.dt, self.strong, self.k = dt, strong, 0

    def __call__(self, t, state, mode):
        return self.strong if self.k % 2 else 0.0

    def next_law_change(self):
        return (self.k + 1) * self.dt

    def on_law_change(self, t, state):
        self.k += 1


def test_mode_changes_at_law_changes_count_towards_chattering() -> None:
    """A law change that switches the contact mode is a mode change like an event's: many of them
    within chatter_window end the run as chattering (they looped unchecked before), and a slide
    that stops at a law change leaves the foot pinned (dx = 0, as a slip_stop event does)."""
    from twolink.control.zero_dynamics import equilibrium
    from twolink.model.parameters import RobotParameters
    from twolink.sim.hybrid import SimulationOptions

    p = RobotParameters()
    state = equilibrium(p, np.pi - 0.5).state()
    ctrl = _Flipping(1e-10, 400.0)  # quicker than the slide stops by itself: every switch is a law change
    traj = simulate(p, ctrl, state, SimulationOptions(t_final=1e-6))
    assert traj.outcome == "chattering", (traj.outcome, traj.message)
    assert "at a law change" in traj.message
    stops = [e for e in traj.events if e.kind == "slip_stop"]
    assert stops and all(e.detail.get("law_change") and e.state[4] == 0.0 for e in stops)
