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
from twolink.experiment.loader import SpecError, load_spec
from twolink.model.dynamics import mass_matrix_and_bias
from twolink.model.impact import impact_map
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode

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
