"""``controller_singular`` from the located guard |beta| - singular_tol says what became singular.

Before, a run ended by the located guard (both methods) had the message
``controller_singular at t = ...`` and an empty reason, unlike the other failures (and unlike
the same outcome raised by the controller itself, reason ``decoupling_near_zero``).
"""

from __future__ import annotations

import math
import re

import pytest

import twolink
from twolink.control.stance import StanceRegulator, decoupling_and_alpha, design_regulator
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.model.parameters import RobotParameters
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
PHI = math.pi - 0.5


def _numbers(message: str) -> dict[str, float]:
    """beta, t, theta1, theta2 and singular_tol as the message prints them."""
    m = re.fullmatch(r"decoupling term \{H1,\{H0,2theta1\+theta2\}\} = (\S+) at t = (\S+) s, theta1 = (\S+), "
                     r"theta2 = (\S+) rad: \|beta\| at or below singular_tol = (\S+) \(the feedback alpha\(x\) "
                     r"needs 1/beta\)", message)
    assert m, message
    return dict(zip(("beta", "t", "theta1", "theta2", "tol"), map(float, m.groups())))


@pytest.mark.parametrize("method", ["RK45", "compiled"])
def test_the_located_crossing_names_beta_time_and_tolerance(method: str) -> None:
    """|beta| on the 0.3 rad orbit falls back through 0.0367 near t = 0.128 s (see test_stance)."""
    tol = 0.0367
    eq = equilibrium(P, PHI)
    reg = StanceRegulator(P, design_regulator(P, eq, [-5.0] * 4), make_orbit(P, PHI, 0.3, allow_under_ground=True),
                          singular_tol=tol)
    tr = simulate(P, reg, eq.state(), SimulationOptions(t_final=0.2, method=method))
    assert (tr.outcome, tr.reason) == ("controller_singular", "decoupling_near_zero")
    end = tr.events[-1]
    beta = decoupling_and_alpha(P, end.state[[2, 3, 6, 7]])[0]
    shown = _numbers(tr.message)
    assert shown["t"] == pytest.approx(end.t, rel=1e-5) and 0.12 < end.t < 0.13
    assert shown["beta"] == pytest.approx(beta, rel=1e-3) and abs(beta) == pytest.approx(tol, abs=1e-12)
    assert shown["tol"] == tol
    assert shown["theta1"] == pytest.approx(end.state[2], abs=1e-4)
    assert shown["theta2"] == pytest.approx(end.state[3], abs=1e-4)
    assert end.detail == {"beta": pytest.approx(beta, rel=1e-12), "singular_tol": tol}


@pytest.mark.parametrize("method", ["RK45", "compiled"])
def test_a_spec_whose_singular_tol_exceeds_beta_at_the_start(method: str) -> None:
    """|beta| = 0.03678 at the equilibrium; singular_tol 0.05 ends the run there, through the spec."""
    spec = {"name": "singular", "initial": {"equilibrium": True},
            "controller": {"type": "regulator", "singular_tol": 0.05, "orbit": {"amplitude": 0.15}},
            "simulation": {"t_final": 0.5, "method": method}}
    result = twolink.run(spec)
    assert result.outcome == "controller_singular"
    shown = _numbers(result.message)
    beta = decoupling_and_alpha(P, equilibrium(P, PHI).state()[[2, 3, 6, 7]])[0]
    assert shown["t"] == 0.0 and shown["tol"] == 0.05
    assert shown["beta"] == pytest.approx(beta, rel=1e-3) and abs(beta) < 0.05
    assert result.events[-1]["kind"] == "controller_singular"
    assert result.events[-1]["detail"]["singular_tol"] == 0.05
