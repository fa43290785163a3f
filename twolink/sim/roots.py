"""Brent's root finder (scipy's ``brentq``, operation for operation), written once for every caller.

The algorithm of scipy's C ``brentq`` (R. P. Brent, "Algorithms for Minimization without
Derivatives", 1973, ch. 4) is `brent_step`, one iteration as a compiled kernel
(`twolink.model.jit`) that works on the iteration's state in a small array and hands the next
point back to its caller, who evaluates the function there ("reverse communication"). So the
same kernel serves a function numba cannot compile and one it can:

- `brentq` drives it for a Python function (the flight planner's Eq. 6 residual,
  `twolink.control.flight`), so that planning a flight does not import scipy.optimize (~0.3 s
  of every run);
- the compiled integrator drives it in compiled code for an event guard on the dense output
  (`twolink.sim.compiled`).

The reference path of the simulator (`twolink.sim.hybrid`) calls scipy's ``brentq`` itself;
tests/test_planner.py checks that `brentq` gives scipy's roots to the last bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..model.jit import jit

__all__ = ["BRENT_STATE", "XCUR", "FCUR", "brent_state", "brent_step", "brentq"]

#: Length of Brent's state array: (xpre, xcur, xblk, fpre, fcur, fblk, spre, scur), scipy's names.
BRENT_STATE = 8
#: Where the state holds the current iterate and the function's value there.
XCUR, FCUR = 1, 4


@jit
def brent_state(xa, fa, xb, fb):
    """Brent's state at the start: the bracket [xa, xb] with f(xa) = fa, f(xb) = fb of opposite signs."""
    w = np.zeros(BRENT_STATE)
    w[0], w[1], w[3], w[4] = xa, xb, fa, fb
    return w


@jit
def brent_step(w, xtol, rtol):
    """One iteration of Brent's method on the state ``w`` (`BRENT_STATE` floats), in place.

    ``w[FCUR]`` must hold f at ``w[XCUR]``. Returns True when ``w[XCUR]`` is the root (the bracket
    is narrower than (xtol + rtol |x|) / 2, or f is 0 there); otherwise ``w[XCUR]`` is the next
    point, and the caller stores f there in ``w[FCUR]`` before the next step.
    """
    xpre, xcur, xblk, fpre, fcur, fblk, spre, scur = w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]
    if fpre != 0.0 and fcur != 0.0 and (np.signbit(fpre) != np.signbit(fcur)):
        xblk, fblk = xpre, fpre
        spre = scur = xcur - xpre
    if abs(fblk) < abs(fcur):
        xpre, xcur, xblk = xcur, xblk, xcur
        fpre, fcur, fblk = fcur, fblk, fcur
    delta = (xtol + rtol * abs(xcur)) / 2.0
    sbis = (xblk - xcur) / 2.0
    done = fcur == 0.0 or abs(sbis) < delta
    if not done:
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre, scur = scur, stry  # good short step
            else:
                spre = scur = sbis  # bisect
        else:
            spre = scur = sbis  # bisect
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
    w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7] = xpre, xcur, xblk, fpre, fcur, fblk, spre, scur
    return done


def brentq(f: Callable[[float], float], xa: float, xb: float, xtol: float, rtol: float, maxiter: int = 100) -> float:
    """Root of ``f`` in [xa, xb] (f(xa) f(xb) <= 0) by Brent's method: scipy's ``brentq``, operation for operation.

    Raises ``ValueError`` when f has the same sign at both ends, as scipy does. After ``maxiter``
    iterations it returns its last iterate (scipy's ``disp=False``).
    """
    fa, fb = f(xa), f(xb)
    if fa * fb > 0.0:
        raise ValueError("f(a) and f(b) must have different signs")
    if fa == 0.0:
        return xa
    if fb == 0.0:
        return xb
    w = brent_state(xa, fa, xb, fb)
    for _ in range(maxiter):
        if brent_step(w, xtol, rtol):
            break
        w[FCUR] = f(float(w[XCUR]))
    return float(w[XCUR])
