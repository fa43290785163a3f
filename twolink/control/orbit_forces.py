"""Ground force along orbits of the zero dynamics (paper Figure 4): statistics and amplitude scans.

On an orbit of Eqs. 1-4 with the foot pinned the regulator's v vanishes, so the torque is
alpha(w(t)) and the ground force the foot needs follows from the stance dynamics
(`twolink.control.stance.orbit_ground_force`). These pure functions summarise that force
and find the orbit amplitudes at which it first leaves the static friction cone and first
needs Fy < 0. Units: N, rad.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..model.parameters import RobotParameters
from .stance import orbit_ground_force
from .zero_dynamics import OrbitError, make_orbit

#: Samples per orbit period for the ground-force curves.
FORCE_SAMPLES = 400
#: Bisection stops when the amplitude bracket is narrower than this [rad].
BISECTION_TOL = 1e-6


def force_stats(p: RobotParameters, F: np.ndarray) -> dict[str, Any]:
    """Cone margin, extremes and which side(s) of the static cone a force curve (N, 2) leaves.

    "left" is Fx < 0 (the paper's small orbit leaves the cone on its left side).
    """
    fx, fy = F[:, 0], F[:, 1]
    margin = p.mu_s * fy - np.abs(fx)
    out = margin < 0
    sides = [s for s, sel in (("left", out & (fx < 0)), ("right", out & (fx > 0))) if sel.any()]
    return {
        "min_cone_margin": float(margin.min()),
        "min_Fy": float(fy.min()), "max_Fy": float(fy.max()),
        "min_Fx": float(fx.min()), "max_Fx": float(fx.max()),
        "leaves_cone": bool(out.any()),
        "leaves_cone_sides": sides,
        "leaves_cone_side": "both" if len(sides) == 2 else sides[0] if sides else "none",
        "needs_negative_Fy": bool((fy < 0).any()),
        "fraction_outside_cone": float(out.mean()),
    }


def _bisect(f: Callable[[float], bool], lo: float, hi: float) -> float:
    """Smallest amplitude in (lo, hi] where ``f`` is true, given f(lo) false and f(hi) true."""
    while hi - lo > BISECTION_TOL:
        mid = 0.5 * (lo + hi)
        if f(mid):
            hi = mid
        else:
            lo = mid
    return hi


def amplitude_scan(
    p: RobotParameters, phi: float, amplitudes: Sequence[float]
) -> tuple[dict[str, Any], dict[str, list]]:
    """Scan orbit amplitudes for the first cone exit and the first Fy < 0, refined by bisection.

    Amplitudes without a valid orbit (separatrix, or a mass under the ground) are skipped.
    Returns (result, table): ``cone_exit_amplitude`` and ``negative_fy_amplitude`` [rad]
    (None when not reached in the scan), the largest valid amplitude, and the per-amplitude
    table of min cone margin and min Fy [N].
    """
    cache: dict[float, tuple[float, float] | None] = {}

    def stats(a: float) -> tuple[float, float] | None:
        if a not in cache:
            try:
                orbit = make_orbit(p, phi, a, 0.0)
            except OrbitError:
                cache[a] = None
            else:
                _, F = orbit_ground_force(p, orbit, FORCE_SAMPLES)
                cache[a] = (float(np.min(p.mu_s * F[:, 1] - np.abs(F[:, 0]))), float(np.min(F[:, 1])))
        return cache[a]

    table: dict[str, list] = {"amplitude": [], "min_cone_margin": [], "min_Fy": []}
    for a in (float(x) for x in amplitudes):
        s = stats(a)
        if s is not None:
            table["amplitude"].append(a)
            table["min_cone_margin"].append(s[0])
            table["min_Fy"].append(s[1])
    valid = table["amplitude"]
    result: dict[str, Any] = {
        "scan_valid": len(valid), "largest_valid_amplitude": max(valid) if valid else None,
    }
    for key, col, index in (("cone_exit_amplitude", "min_cone_margin", 0), ("negative_fy_amplitude", "min_Fy", 1)):
        k = next((i for i, v in enumerate(table[col]) if v < 0), None)
        if k is None:
            result[key] = None
            continue
        hi = valid[k]
        lo = valid[k - 1] if k > 0 else 0.0
        s_lo = stats(lo)
        if s_lo is None or s_lo[index] < 0:
            result[key] = hi  # no bracket below the first scanned amplitude: report that one
            continue
        result[key] = _bisect(lambda a: (stats(a) or (0.0, 0.0))[index] < 0, lo, hi)
    return result, table
