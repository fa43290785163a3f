"""Jacobi elliptic functions sn, cn, dn and the amplitude, and the complete elliptic integral K.

One source for Python and compiled code: `ellipj` is a port of Cephes ``ellpj`` (the
algorithm behind `scipy.special.ellipj`): the arithmetic-geometric mean scale and the
descending Landen (Gauss) transformation (DLMF 22.20(ii)), with the series of DLMF 22.10
near m = 0 and m = 1; dn = sqrt(1 - m sn^2) as scipy's. It is a numba kernel for scalars
(the compiled stance regulator's orbit reference w(t)) and, as ``ellipj.py_func``, evaluates
arrays of ``u`` with numpy: its branches and loop counts depend on ``m`` only, each step is
elementwise in ``u``. `ellipk` is K(m) by the arithmetic-geometric mean (DLMF 19.8.5).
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


def ellipk(m: float) -> float:
    """Complete elliptic integral of the first kind K(m) = pi / (2 AGM(1, sqrt(1 - m))), m = k^2 (DLMF 19.8.5).

    Like `scipy.special.ellipk`: +inf at m = 1, NaN for m > 1 (and for NaN).
    """
    m = float(m)
    if not m <= 1.0:
        return math.nan
    if m == 1.0:
        return math.inf
    a, b = 1.0, math.sqrt(1.0 - m)
    for _ in range(64):  # quadratic convergence: a handful of steps, ~30 as m -> 1
        if abs(a - b) <= _MACHEP * a:
            break
        a, b = 0.5 * (a + b), math.sqrt(a * b)
    return math.pi / (a + b)
