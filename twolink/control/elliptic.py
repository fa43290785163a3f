"""Jacobi elliptic functions sn, cn, dn and the amplitude for compiled code.

`scipy.special.ellipj` cannot be called from numba, so the orbit reference w(t) of the
compiled stance regulator uses this port of Cephes ``ellpj`` (the algorithm behind scipy's
function): the arithmetic-geometric mean scale and the descending Landen (Gauss)
transformation (DLMF 22.20(ii)), with the series of DLMF 22.10 near m = 0 and m = 1; dn = sqrt(1 - m sn^2) as scipy's.
Tested against scipy to rounding error.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.jit import jit

_MACHEP = 1.11022302462515654042e-16


@jit
def ellipj(u: float, m: float) -> tuple[float, float, float, float]:
    """(sn, cn, dn, ph) of argument ``u`` and parameter ``m = k^2`` (0 <= m <= 1), like scipy's ellipj.

    Returns NaNs outside 0 <= m <= 1.
    """
    if not (0.0 <= m <= 1.0):
        return np.nan, np.nan, np.nan, np.nan
    if m < 1.0e-9:
        t = math.sin(u)
        b = math.cos(u)
        ai = 0.25 * m * (u - t * b)
        return t - ai * b, b + ai * t, 1.0 - 0.5 * m * t * t, u - ai
    if m >= 0.9999999999:
        ai = 0.25 * (1.0 - m)
        b = math.cosh(u)
        t = math.tanh(u)
        phi = 1.0 / b
        twon = b * math.sinh(u)
        sn = t + ai * (twon - u) / (b * b)
        ph = 2.0 * math.atan(math.exp(u)) - 0.5 * math.pi + ai * (twon - u) / b
        ai *= t * phi
        return sn, phi - ai * (twon - u), phi + ai * (twon + u), ph
    a = np.empty(9)
    c = np.empty(9)
    a[0] = 1.0
    b = math.sqrt(1.0 - m)
    c[0] = math.sqrt(m)
    twon = 1.0
    i = 0
    while abs(c[i] / a[i]) > _MACHEP:  # arithmetic-geometric mean scale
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
    while True:  # backward (descending Landen) recurrence for the amplitude
        t = c[i] * math.sin(phi) / a[i]
        phi = (math.asin(t) + phi) / 2.0
        i -= 1
        if i == 0:
            break
    sn = math.sin(phi)
    return sn, math.cos(phi), math.sqrt(1.0 - m * sn * sn), phi
