"""Jacobi elliptic functions sn, cn, dn and the amplitude, and the complete elliptic integral K.

One source for Python and compiled code: `ellipj` is a port of Cephes ``ellpj`` (the
algorithm behind `scipy.special.ellipj`): the arithmetic-geometric mean scale and the
descending Landen (Gauss) transformation (DLMF 22.20(ii)), with the series of DLMF 22.10
near m = 0 and m = 1; dn = sqrt(1 - m sn^2) as scipy's. It is a numba kernel for scalars
(the compiled stance regulator's orbit reference w(t)) and, as ``ellipj.py_func``, evaluates
arrays of ``u`` with numpy: its branches and loop counts depend on ``m`` only, each step is
elementwise in ``u``. `ellipk` is K(m), a port of Cephes ``ellpk`` (scipy's ``ellipk``).
Both are tested against scipy to rounding error (`tests/test_elliptic.py`).
"""

from __future__ import annotations

import math

import numpy as np

from ..model.jit import jit

_MACHEP = 1.11022302462515654042e-16


@jit
def ellipj(u, m: float):
    """(sn, cn, dn, ph) of argument ``u`` and parameter ``m = k^2`` (0 <= m <= 1), like scipy's ellipj.

    ``u`` a float (compiled or not) or, through ``ellipj.py_func``, a numpy array. Returns NaNs
    outside 0 <= m <= 1.
    """
    if not (0.0 <= m <= 1.0):
        nan = u * 0.0 + np.nan
        return nan, nan, nan, nan
    if m < 1.0e-9:
        t = np.sin(u)
        b = np.cos(u)
        ai = 0.25 * m * (u - t * b)
        return t - ai * b, b + ai * t, 1.0 - 0.5 * m * t * t, u - ai
    if m >= 0.9999999999:
        ai = 0.25 * (1.0 - m)
        b = np.cosh(u)
        t = np.tanh(u)
        phi = 1.0 / b
        twon = b * np.sinh(u)
        sn = t + ai * (twon - u) / (b * b)
        ph = 2.0 * np.arctan(np.exp(u)) - 0.5 * np.pi + ai * (twon - u) / b
        ai *= t * phi
        return sn, phi - ai * (twon - u), phi + ai * (twon + u), ph
    a = np.empty(9)
    c = np.empty(9)
    a[0] = 1.0
    b = math.sqrt(1.0 - m)
    c[0] = math.sqrt(m)
    twon = 1.0
    i = 0
    while abs(c[i] / a[i]) > _MACHEP:  # arithmetic-geometric mean scale (depends on m only)
        if i > 7:
            break
        ai = a[i]
        i += 1
        c[i] = (ai - b) / 2.0
        t = math.sqrt(ai * b)
        a[i] = (ai + b) / 2.0
        b = t
        twon *= 2.0
    phi = twon * a[i] * u
    while True:  # backward (descending Landen) recurrence for the amplitude, elementwise in u
        t = c[i] * np.sin(phi) / a[i]
        phi = (np.arcsin(t) + phi) / 2.0
        i -= 1
        if i == 0:
            break
    sn = np.sin(phi)
    return sn, np.cos(phi), np.sqrt(1.0 - m * sn * sn), phi


# Cephes ellpk: K(1 - x) = P(x) - log(x) Q(x) on 0 < x <= 1 (relative error 2.5e-16), highest power first.
_ELLPK_P = (
    1.37982864606273237150E-4, 2.28025724005875567385E-3, 7.97404013220415179367E-3, 9.85821379021226008714E-3,
    6.87489687449949877925E-3, 6.18901033637687613229E-3, 8.79078273952743772254E-3, 1.49380448916805252718E-2,
    3.08851465246711995998E-2, 9.65735902811690126535E-2, 1.38629436111989062502E0,
)
_ELLPK_Q = (
    2.94078955048598507511E-5, 9.14184723865917226571E-4, 5.94058303753167793257E-3, 1.54850516649762399335E-2,
    2.39089602715924892727E-2, 3.01204715227604046988E-2, 3.73774314173823228969E-2, 4.88280347570998239232E-2,
    7.03124996963957469739E-2, 1.24999999999870820058E-1, 4.99999999999999999821E-1,
)
_LOG4 = 1.3862943611198906188E0


def _polevl(x: float, coefficients: tuple[float, ...]) -> float:
    acc = coefficients[0]
    for c in coefficients[1:]:
        acc = acc * x + c
    return acc


def _ellpk(x: float) -> float:
    """Cephes ``ellpk``: K(m) of the complementary parameter x = 1 - m."""
    if x < 0.0:
        return math.nan
    if x > 1.0:  # m < 0: K(m) = K(1 - 1/x) / sqrt(x) (DLMF 19.7.5)
        return 0.0 if math.isinf(x) else _ellpk(1.0 / x) / math.sqrt(x)
    if x > _MACHEP:
        return _polevl(x, _ELLPK_P) - math.log(x) * _polevl(x, _ELLPK_Q)
    if x == 0.0:
        return math.inf
    return _LOG4 - 0.5 * math.log(x)


def ellipk(m: float) -> float:
    """Complete elliptic integral of the first kind K(m), m = k^2 (DLMF 19.2.8), like `scipy.special.ellipk`.

    Cephes ``ellpk`` of 1 - m (the algorithm behind scipy's function): a polynomial
    approximation with the logarithmic singularity at m = 1 explicit. +inf at m = 1, NaN for
    m > 1 (and for NaN).
    """
    m = float(m)
    if math.isnan(m):
        return math.nan
    return _ellpk(1.0 - m)
