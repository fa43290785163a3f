"""Restitution at touchdown, and Zeno accumulations of impacts continued from their limit (issue 19, item 15).

With a coefficient of restitution e > 0 the foot bounces (Newton's law on its normal velocity,
`twolink.model.impact.impact_map`), and a bouncing robot can have infinitely many impacts before a
finite time (the bouncing ball). The simulator detects the accumulation and continues from its limit
on the ground (`twolink.sim.zeno`); these tests check it against a closed form, against the contact
logic at the limit, and check that the paper's inelastic impact (e = 0) is unchanged bit for bit.

The closed form. The straight robot standing upright (theta1 = 0, theta2 = pi: foot, joint and tip on
one vertical line, model notes) at rest in shape, under u = 0, translates rigidly in flight (gravity
alone, every mass falls alike). Its foot impact is vertical: the line of the links is the line of the
impulse, so it turns nothing (checked below) and the whole robot gets v+_y = -e v_y. Dropped from
h0, it lands at t_1 = sqrt(2 h0 / g) at v_1 = sqrt(2 g h0); flight k lasts 2 e^k v_1 / g, so the
impacts accumulate at

    t_inf = t_1 + (2 e v_1 / g) / (1 - e).

The Runge-Kutta method integrates the quadratic flights exactly and each touchdown is located to a
few machine epsilons, so the touchdown times match to rounding (~1e-15 s each); the geometric
extrapolation from the last flight is exact for this sequence, so t_inf is also matched to rounding.
The tolerance, 1e-12 s, is that rounding times the ~30 impacts with a wide margin; a detector that
stopped one bounce early without extrapolating would be off by the remainder (~1e-9 s), one that
extrapolated a non-geometric tail by far more.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from helpers import energy_independent, point_momenta
from test_impact import _random_robot, random_pre_impact
from twolink.control.base import ZeroTorque
from twolink.experiment.build import build
from twolink.experiment.loader import SpecError, load_spec
from twolink.experiment.metrics import simulate_metrics, zeno_resolved
from twolink.model.contact import consistent_ground_mode
from twolink.model.dynamics import mass_matrix_and_bias
from twolink.model.impact import impact_map
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import SimulationOptions, simulate
from twolink.sim.zeno import accumulation

METHODS = ("compiled", "RK45")
ROOT = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------------------------
# The impact map with restitution
# ----------------------------------------------------------------------------------------------


def _plastic_reference(p: RobotParameters, state: np.ndarray):
    """The inelastic impact map as it was before the coefficient of restitution existed (commit
    f7b60c8), kept here as the bit-for-bit reference of e = 0: (post state, impulse, mode, direction)."""
    M, _ = mass_matrix_and_bias(p, state)
    Minv = np.linalg.inv(M)
    W = Minv[0:2, 0:2]
    v_foot = state[4:6]
    stick = -np.linalg.solve(W, v_foot)
    post = state.copy()
    if stick[1] >= 0.0 and abs(stick[0]) <= p.mu_s * stick[1]:
        post[4:8] = state[4:8] + Minv[:, 0:2] @ stick
        post[4:6] = 0.0
        return post, (float(stick[0]), float(stick[1])), Mode.STANCE, 0
    s = -1 if stick[0] > 0 else 1
    direction_vec = np.array([-p.mu_d * s, 1.0])
    ly = -v_foot[1] / float(W[1] @ direction_vec)
    impulse = direction_vec * ly
    post[4:8] = state[4:8] + Minv[:, 0:2] @ impulse
    post[5] = 0.0
    return post, (float(impulse[0]), float(impulse[1])), Mode.SLIDE, s


def test_zero_restitution_is_the_inelastic_impact_bit_for_bit() -> None:
    rng = np.random.default_rng(19)
    modes = set()
    for i in range(400):
        p = RobotParameters() if i % 2 else _random_robot(rng)
        assert p.restitution == 0.0
        pre = random_pre_impact(rng, p)
        post, impulse, mode, direction = _plastic_reference(p, pre)
        r = impact_map(p, pre)
        np.testing.assert_array_equal(r.state, post)
        assert r.impulse == impulse and r.mode is mode and r.direction == direction and r.restitution == 0.0
        modes.add(mode)
    assert modes == {Mode.STANCE, Mode.SLIDE}


def _newton_by_momenta(p: RobotParameters, pre: np.ndarray, e: float, s: int) -> tuple[np.ndarray, np.ndarray]:
    """Post state and impulse of Newton's law from the momentum balances alone (cf. tests/test_impact.py):
    the foot leaves at dy = -e dy_pre; s = 0 sticks (dx = 0), s = +-1 slides with Lx = -mu_d s Ly.
    Angular momentum about the contact point and of the tip about the joint are conserved."""
    foot = pre[:2].copy()
    P0, L0, L30 = point_momenta(p, pre, foot)

    def post_of(z):
        post = pre.copy()
        post[5] = -e * pre[5]
        if s == 0:
            post[4], (post[6], post[7]) = 0.0, z
        else:
            post[4], post[6], post[7] = z[0], z[1], z[2]
        return post

    def residuals(z):
        P, L, L3 = point_momenta(p, post_of(z), foot)
        r = [L - L0, L3 - L30]
        if s != 0:
            r.append((P - P0)[0] + p.mu_d * s * (P - P0)[1])
        return np.array(r)

    n = 2 if s == 0 else 3
    r0 = residuals(np.zeros(n))  # affine: n + 1 evaluations solve it exactly
    A = np.column_stack([residuals(c) - r0 for c in np.eye(n)])
    post = post_of(np.linalg.solve(A, -r0))
    return post, point_momenta(p, post, foot)[0] - P0


@pytest.mark.parametrize("robots", ["paper", "random"])
def test_newton_restitution_from_the_momentum_balances_and_no_energy_created(robots: str) -> None:
    """For e > 0: the foot leaves at exactly -e dy_pre (or, where Newton's law would create energy, at
    -e' dy_pre with the smaller e' the map reports); sticks exactly when the sticking impulse is in the
    static cone, else slides along s with |Lx| = mu_d Ly and keeps slipping along s; the state is what
    the momentum balances give; and no impact gains kinetic energy. Both the uncapped and the capped
    case occur (Newton's law with friction gains energy where the foot's motions are coupled)."""
    rng = np.random.default_rng(7 if robots == "paper" else 8)
    seen = {"stick": 0, "slide": 0, "capped": 0}
    for i in range(600):
        p = RobotParameters() if robots == "paper" else _random_robot(rng)
        e = (0.3, 0.6, 0.9)[i % 3]
        p = dataclasses.replace(p, restitution=e)
        pre = random_pre_impact(rng, p)
        r = impact_map(p, pre)
        e_used = r.restitution
        assert 0.0 <= e_used <= e
        if e_used < e:
            seen["capped"] += 1
        assert r.mode is Mode.FLIGHT and r.state[5] == e_used * -pre[5] > 0.0
        np.testing.assert_array_equal(r.state[:4], pre[:4])
        lx, ly = r.impulse
        assert ly > 0.0
        # which of stick or slide: decided by the sticking impulse of Newton's law, from the balances
        _, stick = _newton_by_momenta(p, pre, e_used, 0)
        if stick[1] >= 0 and abs(stick[0]) <= p.mu_s * stick[1] * (1 - 1e-9):
            assert r.direction == 0, (p, pre)
        if r.direction == 0:
            seen["stick"] += 1
            post, impulse = _newton_by_momenta(p, pre, e_used, 0)
            assert r.state[4] == 0.0
        else:
            seen["slide"] += 1
            post, impulse = _newton_by_momenta(p, pre, e_used, r.direction)
            assert lx == pytest.approx(-p.mu_d * r.direction * ly, rel=1e-12)
            assert r.state[4] * r.direction > 0.0  # slips along its direction, friction opposing it
        scale = 1.0 + float(np.abs(pre[4:]).max())
        np.testing.assert_allclose(r.state, post, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(r.impulse, impulse, rtol=1e-8, atol=1e-9 * scale)
        before, after = energy_independent(p, pre), energy_independent(p, r.state)
        kinetic = before - sum(m * p.g * y for m, y in zip((p.m1, p.m2, p.m3), _heights(p, pre)))
        assert after - before <= 1e-11 * kinetic + 1e-12, (p, pre, e, e_used)
    assert seen["stick"] > 50 and seen["slide"] > 50 and seen["capped"] > 5, seen


def _heights(p: RobotParameters, s: np.ndarray) -> tuple[float, float, float]:
    y, t1, t2 = s[1], s[2], s[3]
    yj = y + p.l1 * math.cos(t1)
    return y, yj, yj - p.l2 * math.cos(t1 + t2)


def test_decoupled_impact_keeps_newtons_coefficient_and_loses_the_closed_form_energy() -> None:
    """The straight upright robot (the foot's normal and tangential motions decoupled): the coefficient
    is never lowered, and a vertical landing loses exactly (1 - e^2) of its kinetic energy."""
    p = RobotParameters(restitution=0.5)
    pre = np.array([0.0, 0.0, 0.0, math.pi, 0.0, -2.0, 0.0, 0.0])
    r = impact_map(p, pre)
    assert r.restitution == 0.5 and r.mode is Mode.FLIGHT and r.direction == 0
    assert r.impulse[0] == pytest.approx(0.0, abs=1e-12)
    assert r.impulse[1] == pytest.approx(1.5 * 2.0 * p.total_mass, rel=1e-12)
    np.testing.assert_allclose(r.state[4:], [0.0, 1.0, 0.0, 0.0], atol=1e-12)
    lost = energy_independent(p, pre) - energy_independent(p, r.state)
    assert lost == pytest.approx((1 - 0.5**2) * 0.5 * p.total_mass * 2.0**2, rel=1e-12)


def test_restitution_out_of_range_is_refused() -> None:
    pre = np.array([0.0, 0.0, 0.0, math.pi, 0.0, -2.0, 0.0, 0.0])
    for e in (1.0, -0.1):
        with pytest.raises(ValueError, match="restitution"):
            impact_map(RobotParameters(restitution=e), pre)


# ----------------------------------------------------------------------------------------------
# The spec
# ----------------------------------------------------------------------------------------------


_SPEC = """\
name: bounce
initial: {{theta1: 0, theta2: pi, y: 0.1}}
controller: {{type: zero}}
robot: {{restitution: {e}}}
simulation: {{t_final: 0.6}}
outputs: {{report: false, recording: false}}
"""


@pytest.mark.parametrize("value", ["1", "1.0", "-0.2", "2"])
def test_spec_restitution_outside_0_1_is_refused(tmp_path: Path, value: str) -> None:
    spec = tmp_path / "bounce.yaml"
    spec.write_text(_SPEC.format(e=value))
    with pytest.raises(SpecError) as info:
        load_spec(spec)
    message = str(info.value)
    assert "robot.restitution" in message and "must be in [0, 1)" in message and str(spec) in message


def test_cli_validate_refuses_restitution_1_with_exit_2(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from twolink.cli import main

    spec = tmp_path / "bounce.yaml"
    spec.write_text(_SPEC.format(e="1"))
    result = CliRunner().invoke(main, ["validate", str(spec)])
    assert result.exit_code == 2
    assert "robot.restitution: must be in [0, 1) (got 1;" in result.output + (result.stderr or "")


def test_spec_default_restitution_keeps_the_spec_hash_and_summary_of_committed_runs() -> None:
    """robot.restitution at its default, 0, hashes as before the key existed, and the run's robot
    parameters (summary.json, dataset metadata) do not list it: the committed reports still agree."""
    import json

    spec = load_spec(ROOT / "experiments" / "drop.yaml")
    summary = json.loads((ROOT / "reports" / "drop" / "summary.json").read_text())
    assert spec.robot.restitution == 0.0
    assert spec.spec_hash() == summary["spec_hash"]
    assert spec.robot.to_parameters().as_dict() == summary["robot"]
    bouncy = load_spec(ROOT / "experiments" / "drop.yaml", ["robot.restitution=0.5"])
    assert bouncy.spec_hash() != spec.spec_hash()
    assert bouncy.robot.to_parameters().as_dict()["restitution"] == 0.5


# ----------------------------------------------------------------------------------------------
# The detector
# ----------------------------------------------------------------------------------------------


def test_accumulation_of_a_geometric_sequence_is_its_sum() -> None:
    r, t1, d1 = 0.6, 0.3, 0.2
    times = [t1 + d1 * (1 - r**k) / (1 - r) for k in range(8)]  # t1, t1 + d1, t1 + d1 + d1 r, ...
    acc = accumulation(times)
    assert acc is not None
    assert acc.t_limit == pytest.approx(t1 + d1 / (1 - r), abs=1e-14)
    assert acc.ratio == pytest.approx(r, rel=1e-12) and acc.impacts == 8
    assert acc.remainder == pytest.approx(d1 * r**7 / (1 - r), rel=1e-10)
    assert accumulation(times[:4]) is None  # three flights: one fewer than the default four
    assert accumulation(times[:4], flights=3) is not None


def test_accumulation_refuses_sequences_that_are_not_geometric() -> None:
    harmonic = np.cumsum([1.0 / k for k in range(1, 12)])  # flights 1/k: no accumulation at all
    assert accumulation(list(harmonic)) is None
    squares = np.cumsum([1.0 / k**2 for k in range(1, 12)])  # accumulates, but not geometrically
    assert accumulation(list(squares)) is None
    growing = np.cumsum([0.1 * 1.1**k for k in range(8)])
    assert accumulation(list(growing)) is None
    drifting = np.cumsum([0.1, 0.05, 0.04, 0.034, 0.03])  # ratios 0.5, 0.8, 0.85, 0.88
    assert accumulation(list(drifting)) is None
    with pytest.raises(ValueError, match="at least 3"):
        accumulation([0.0, 1.0, 1.5, 1.75], flights=2)


# ----------------------------------------------------------------------------------------------
# The simulator: the bouncing robot
# ----------------------------------------------------------------------------------------------


E, H0 = 0.5, 0.1


def _upright_drop(method: str, t_after: float = 1.0):
    p = RobotParameters(restitution=E)
    v1, t1 = math.sqrt(2 * p.g * H0), math.sqrt(2 * H0 / p.g)
    t_inf = t1 + (2 * E * v1 / p.g) / (1 - E)
    start = np.array([0.0, H0, 0.0, math.pi, 0.0, 0.0, 0.0, 0.0])
    traj = simulate(p, ZeroTorque(), start, SimulationOptions(t_final=t_inf + t_after, method=method))
    return p, traj, t1, v1, t_inf


@pytest.mark.parametrize("method", METHODS)
def test_bouncing_upright_robot_accumulates_at_the_closed_form_time_and_then_stands(method: str) -> None:
    p, traj, t1, v1, t_inf = _upright_drop(method)
    assert traj.outcome == "completed", traj.message
    touchdowns = [e for e in traj.events if e.kind == "touchdown"]
    (zeno,) = [e for e in traj.events if e.kind == "zeno"]
    assert zeno_resolved(traj) == 1
    # every touchdown at the bouncing ball's time, each a vertical impact that turns nothing
    for k, e in enumerate(touchdowns):
        assert e.t == pytest.approx(t1 + sum(2 * E**j * v1 / p.g for j in range(1, k + 1)), abs=1e-12)
        lx, ly = e.detail["impulse"]
        assert e.detail["bounce"] is True and e.mode_after is Mode.FLIGHT
        assert abs(lx) <= 1e-12 * ly
        assert e.state[5] == pytest.approx(E**(k + 1) * v1, rel=1e-9)
        np.testing.assert_allclose(e.state[[2, 3, 4, 6, 7]], [0.0, math.pi, 0.0, 0.0, 0.0], atol=1e-12)
    assert len(touchdowns) == zeno.detail["impacts"] >= 20
    # the accumulation: at t_inf, from the last impact, the ground mode there
    assert zeno.t == pytest.approx(t_inf, abs=1e-12)
    assert zeno.detail["t_last_impact"] == touchdowns[-1].t < zeno.t <= touchdowns[-1].t + 1e-9
    assert zeno.detail["ratio"] == pytest.approx(E, rel=1e-6)
    assert zeno.mode_before is Mode.FLIGHT and zeno.mode_after is Mode.STANCE
    assert zeno.state[1] == 0.0 and zeno.state[5] == 0.0
    np.testing.assert_allclose(zeno.state, [0.0, 0.0, 0.0, math.pi, 0.0, 0.0, 0.0, 0.0], atol=1e-12)
    assert traj.events[-1] is zeno  # nothing after it: it stands
    # it stands, exactly balanced (up to the rounding of pi), until t_final
    after = traj.t > zeno.t
    assert all(m is Mode.STANCE for m, a in zip(traj.mode, after) if a) and traj.mode[-1] is Mode.STANCE
    assert traj.t[-1] == pytest.approx(t_inf + 1.0, abs=1e-12)
    np.testing.assert_allclose(traj.state[-1], [0.0, 0.0, 0.0, math.pi, 0.0, 0.0, 0.0, 0.0], atol=1e-9)
    # rows each side of the limit: flight (the limit of the flights) then stance
    rows = np.nonzero(traj.t == zeno.t)[0]
    assert [traj.mode[i] for i in rows] == [Mode.FLIGHT, Mode.STANCE]


def test_bouncing_upright_robot_same_on_both_integrators() -> None:
    (_, a, *_), (_, b, *_) = _upright_drop("compiled", 0.1), _upright_drop("RK45", 0.1)
    assert [e.kind for e in a.events] == [e.kind for e in b.events]
    np.testing.assert_allclose([e.t for e in a.events], [e.t for e in b.events], rtol=0, atol=1e-12)


def _lean_drop(method: str, theta1: float, dx: float, horizon: float | None = None, t_final: float = 0.5):
    p = RobotParameters(restitution=E)
    start = np.array([0.0, 0.05, theta1, math.pi, dx, 0.0, 0.0, 0.0])
    options = SimulationOptions(t_final=t_final, method=method)
    if horizon is not None:
        options = dataclasses.replace(options, zeno_horizon=horizon)
    return p, simulate(p, ZeroTorque(), start, options)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("theta1, dx, ground", [(0.05, 0.0, Mode.STANCE), (0.02, 1.0, Mode.SLIDE)])
def test_leaning_robot_continues_from_the_limit_in_the_consistent_ground_mode(method, theta1, dx, ground):
    """A leaning robot (its impacts turn it, so the flights are not exactly geometric) dropped still,
    or moving sideways: the accumulation is found, and the run continues from its limit in the mode
    the contact logic gives there (stance, or a slide along the foot's velocity); the limit does not
    depend on when the detector jumps (a 100 times smaller horizon)."""
    p, traj = _lean_drop(method, theta1, dx)
    (zeno,) = [e for e in traj.events if e.kind == "zeno"]
    i = traj.events.index(zeno)
    last = traj.events[i - 1]
    assert last.kind == "touchdown" and last.detail["bounce"] and zeno.detail["t_last_impact"] == last.t
    assert 0.0 < zeno.t - last.t <= 1e-9
    flights = np.diff([e.t for e in traj.events[:i] if e.kind == "touchdown"])
    assert np.all(flights[1:] < flights[:-1])  # they shrink
    assert zeno.detail["ratio"] == pytest.approx(E, abs=1e-4)  # e at the limit, where the robot barely moves
    # the limit: the last bounce's state on the ground, in the mode the contact logic gives there
    expected = last.state.copy()
    expected[1] = expected[5] = 0.0
    np.testing.assert_array_equal(zeno.state, expected)
    mode, direction = consistent_ground_mode(p, zeno.state, 0.0)
    assert (zeno.mode_after, zeno.detail.get("direction", 0)) == (mode, direction) and mode is ground
    if ground is Mode.SLIDE:
        assert direction == np.sign(zeno.state[4]) != 0
    row = np.nonzero(traj.t == zeno.t)[0][-1]
    assert traj.mode[row] is ground and traj.mode[row - 1] is Mode.FLIGHT
    assert zeno_resolved(traj) == 1
    # the same limit when the detector follows the bounces 100 times further
    _, fine = _lean_drop(method, theta1, dx, horizon=1e-11, t_final=zeno.t + 0.01)
    (zeno_fine,) = [e for e in fine.events if e.kind == "zeno"]
    assert zeno_fine.detail["impacts"] > zeno.detail["impacts"]
    assert zeno_fine.t == pytest.approx(zeno.t, abs=1e-10)
    np.testing.assert_allclose(zeno_fine.state, zeno.state, rtol=0, atol=1e-8)
    assert zeno_fine.mode_after is zeno.mode_after


class _PullsTheFootUp:
    """No torque in flight, so a dropped robot falls back after every bounce; a strong torque whenever
    the simulator asks what it would do on the ground, one that would need Fy < 0 to keep the foot
    there in stance and in either slide. No ground mode is consistent at the bounces' limit."""

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        return 0.0 if mode is Mode.FLIGHT else -500.0

    def compiled_law(self, mode: Mode) -> tuple:
        """The flights on the compiled integrator (u = 0); no ground phase is ever integrated."""
        from twolink.control.laws import constant_law

        return constant_law(0.0 if mode is Mode.FLIGHT else -500.0)


@pytest.mark.parametrize("method", METHODS)
def test_accumulation_without_a_consistent_ground_mode_ends_chattering(method: str) -> None:
    p = RobotParameters(restitution=E)
    start = np.array([0.0, 0.05, 0.3, 2.0, 0.0, 0.0, 0.0, 0.0])
    traj = simulate(p, _PullsTheFootUp(), start, SimulationOptions(t_final=1.0, method=method))
    assert traj.outcome == "chattering"
    assert "impacts accumulate" in traj.message and "no ground contact mode is consistent" in traj.message
    assert zeno_resolved(traj) == 0
    last = traj.events[-1]
    assert last.kind == "touchdown" and last.detail["bounce"]
    limit = last.state.copy()
    limit[1] = limit[5] = 0.0
    assert consistent_ground_mode(p, limit, -500.0)[0] is Mode.FLIGHT


# ----------------------------------------------------------------------------------------------
# The paper's inelastic impact: nothing bounces, the band point still hops
# ----------------------------------------------------------------------------------------------


def test_hop_map_band_point_still_hops_without_any_accumulation() -> None:
    """(0.52, 3.125) of experiments/hop-map.yaml, run as the map runs it (tests/test_grazing_start.py):
    it ended ``chattering`` before commit 871f88f; with e = 0 no impact bounces, so nothing here is
    an accumulation and it hops."""
    spec = load_spec(ROOT / "experiments" / "hop-map.yaml", [
        "kind=simulate", "grid=null", "expect=[]", "controller.orbit.amplitude=0.52", "controller.orbit.phase=3.125"])
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    metrics, outcome = simulate_metrics(spec, setup, traj)
    assert traj.outcome == "completed", traj.message
    assert outcome == "hopped"
    assert metrics["zeno_resolved"] == 0 and metrics["event_counts"]["zeno"] == 0
    assert not any(e.detail.get("bounce") for e in traj.events)
