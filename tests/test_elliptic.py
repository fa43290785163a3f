"""`twolink.control.elliptic` against scipy (an independent implementation) and against itself.

ellipj: the array form (``ellipj.py_func`` on a numpy array of u, as `Orbit.state` uses it)
agrees with `scipy.special.ellipj` and with the compiled scalar kernel to rounding, on all three
branches (m < 1e-9, m near 1, the Landen recurrence). ellipk: the AGM agrees with
`scipy.special.ellipk`, and K(0) = pi / 2, K -> inf at m = 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ellipj as scipy_ellipj
from scipy.special import ellipk as scipy_ellipk

from twolink.control.elliptic import ellipj, ellipk
from twolink.control.zero_dynamics import make_orbit
from twolink.model.parameters import RobotParameters

MS = [0.0, 1e-12, 5e-10, 1e-9, 0.01, 0.3, 0.5, 0.9, 0.99, 0.999999, 0.9999999999, 0.99999999995, 1.0]


@pytest.mark.parametrize("m", MS + list(np.random.default_rng(3).uniform(0, 1, 12)))
def test_array_ellipj_matches_scipy_and_the_compiled_kernel(m: float) -> None:
    u = np.r_[0.0, 1e-6, -1e-3, np.random.default_rng(4).uniform(-25, 25, 200)]
    ours = np.array(ellipj.py_func(u, m))
    assert ours.shape == (4, u.size)
    np.testing.assert_allclose(ours, np.array(scipy_ellipj(u, m)), rtol=0, atol=2e-13)  # |u| up to 25: phi ~ 2^i u
    compiled = np.array([ellipj(float(x), float(m)) for x in u[:25]]).T
    np.testing.assert_allclose(ours[:, :25], compiled, rtol=0, atol=4e-15)


def test_ellipj_outside_the_unit_interval_is_nan_in_the_shape_of_u() -> None:
    sn, cn, dn, ph = ellipj.py_func(np.array([0.1, 0.2, 0.3]), 1.5)
    for v in (sn, cn, dn, ph):
        assert v.shape == (3,) and np.all(np.isnan(v))
    assert all(math.isnan(v) for v in ellipj(0.3, -0.1))


def _agm_k(m: float) -> float:
    """K(m) = pi / (2 AGM(1, sqrt(1 - m))) (DLMF 19.8.5): an independent algorithm."""
    a, b = 1.0, math.sqrt(1.0 - m)
    for _ in range(60):  # quadratic convergence; rounding may keep a and b one ulp apart
        if abs(a - b) <= 4e-16 * a:
            break
        a, b = 0.5 * (a + b), math.sqrt(a * b)
    return math.pi / (a + b)


ELLIPK_MS = np.r_[MS[:-1], -1e-300, 1e-300, -0.5, -5.0, -1e3, -1e8, 1 - 2.0**-50,
                  np.random.default_rng(5).uniform(-10, 1, 3000), 1 - np.random.default_rng(6).uniform(0, 1e-9, 300)]


def test_ellipk_is_scipys_to_the_bit() -> None:
    """The same algorithm (Cephes ellpk) as scipy's: K, the orbit period and the committed reports unchanged."""
    ours = np.array([ellipk(m) for m in ELLIPK_MS])
    assert np.array_equal(ours, scipy_ellipk(ELLIPK_MS))


def test_ellipk_matches_the_arithmetic_geometric_mean() -> None:
    ours = np.array([ellipk(m) for m in ELLIPK_MS])
    np.testing.assert_allclose(ours, [_agm_k(m) for m in ELLIPK_MS], rtol=1e-15, atol=0)


def test_ellipk_closed_forms_and_limits() -> None:
    assert ellipk(0.0) == pytest.approx(math.pi / 2, rel=1e-16)
    # K(1/2) = Gamma(1/4)^2 / (4 sqrt(pi)) (DLMF 19.6.1 with the lemniscate constant)
    assert ellipk(0.5) == pytest.approx(math.gamma(0.25) ** 2 / (4 * math.sqrt(math.pi)), rel=2e-16)
    assert ellipk(1.0) == math.inf
    assert math.isnan(ellipk(1.0 + 1e-12)) and math.isnan(ellipk(math.nan))
    # near m = 1: K ~ ln(4 / sqrt(1 - m)) (DLMF 19.12.1)
    m1 = 2.0**-46  # 1 - m exactly; the next term of the expansion is O(m1 ln m1)
    assert ellipk(1 - m1) == pytest.approx(math.log(4 / math.sqrt(m1)), rel=1e-13)


def test_orbit_period_and_state_follow_the_pendulum() -> None:
    """The orbit's period from K agrees with a direct quadrature of the pendulum, and w(t) repeats."""
    p = RobotParameters()
    amplitude = 0.5
    orbit = make_orbit(p, math.pi - 0.5, amplitude, 0.7, allow_under_ground=True)
    # T = 4 / omega0 int_0^{pi/2} dphi / sqrt(1 - k^2 sin^2 phi), by the midpoint rule
    n = 20000
    phi = (np.arange(n) + 0.5) * (math.pi / 2) / n
    k = math.sin(amplitude / 2)
    period = 4.0 / orbit.equilibrium.omega0 * float(np.sum(1.0 / np.sqrt(1 - k**2 * np.sin(phi) ** 2))) * (math.pi / 2) / n
    assert orbit.period == pytest.approx(period, rel=1e-9)
    t = np.linspace(0.0, 2.0, 57)
    np.testing.assert_allclose(orbit.state(t + orbit.period), orbit.state(t), atol=1e-12)
    np.testing.assert_allclose(orbit.state(t)[:, 5], orbit.state(float(t[5])), atol=1e-14)
    assert float(np.max(orbit.theta1(t) - orbit.equilibrium.theta1)) <= amplitude + 1e-12
