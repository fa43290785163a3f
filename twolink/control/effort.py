"""The effort of a leg motion, int theta2_d''^2 dt, and its minimisation under Eq. 6 and the clearance (SLSQP).

With more than one bump coefficient (`twolink.control.leg_motion`) the planner
(`twolink.control.flight`) lowers the effort of a plan that cancels the drift (D = n psi_g +
2 pi j, Eq. 6, `twolink.control.holonomy`) and clears the ground (`twolink.control.prediction`)
by SLSQP: the effort is a positive-definite quadratic in the coefficients (`EffortQuadratic`),
so the plans better than a known one lie in an ellipsoid, searched from a grid of starts
(`_grid_starts`) and polished with exact gradients (`minimise_effort`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial.polynomial import polyder

from ..model.parameters import RobotParameters
from .holonomy import DynamicPhaseWithGradient, dynamic_phase
from .leg_motion import as_power_coefficients, bump
from .prediction import ClearanceWithJacobian, clearance_margins, interior_minima_index

__all__ = ["EffortQuadratic", "effort", "minimise_effort"]

def effort(poly: np.ndarray | Polynomial, T: float) -> float:
    """Integral of theta2_d''(t)^2 over the flight [rad^2/s^3], exact for the polynomial in s = t/T.

    With theta2_d'' = sum_i d_i s^i / T^2: int_0^T theta2_d''^2 dt = sum_ij d_i d_j / (i + j + 1) / T^3.
    """
    d = polyder(as_power_coefficients(poly), 2)
    i = np.arange(d.size)
    return float(d @ (1.0 / (i[:, None] + i[None, :] + 1.0)) @ d) / T**3


class EffortQuadratic:
    """effort(base + B c, T) = c^T H c + 2 g^T c + e0 [rad^2/s^3], exactly: theta2_d'' is affine in c.

    ``base`` holds theta2_d's power coefficients at c = 0 and the columns of ``B`` the bumps'. With
    d0, dB their second s-derivatives and Q_ij = 1 / (i + j + 1) / T^3 (as in `effort`):
    H = dB^T Q dB (positive definite, the bumps being independent), g = dB^T Q d0, e0 = d0^T Q d0.
    """

    def __init__(self, base: np.ndarray, B: np.ndarray, T: float):
        d0, dB = polyder(base, 2), polyder(B, 2, axis=0)
        i = np.arange(d0.size)
        gram = 1.0 / (i[:, None] + i[None, :] + 1.0) / T**3
        self.H = dB.T @ gram @ dB
        self.g = dB.T @ gram @ d0
        self.e0 = float(d0 @ gram @ d0)

    def __call__(self, c: np.ndarray) -> np.ndarray:
        """Effort at c, or at each row of a (..., k) array of them."""
        return np.einsum("...i,ij,...j->...", c, self.H, c) + 2.0 * (c @ self.g) + self.e0

    def gradient(self, c: np.ndarray) -> np.ndarray:
        return 2.0 * (self.H @ c + self.g)


#: The multi-start grid over the extra coefficients: points per (whitened) axis, by the number of
#: coefficients, and points along the first coefficient at each of them.
_GRID_PER_AXIS = {2: 41, 3: 13, 4: 7}
_GRID_ALONG_FIRST = 161
#: Distinct grid starts polished by SLSQP.
_STARTS = 4


def _grid_starts(E: EffortQuadratic, D: DynamicPhaseWithGradient, clear: ClearanceWithJacobian,
                 target: float, bound: float) -> list[np.ndarray]:
    """Starts for SLSQP: solutions of D(c) = target of least effort on a grid over the region effort < bound.

    The region is an ellipsoid (the effort is a positive-definite quadratic). Over its shadow on the
    extra coefficients (c_1, ...) -- again an ellipsoid, of the Schur complement S -- a grid is laid
    in coordinates u with (e - e_c)^T S (e - e_c) = |u|^2; at each grid point the first coefficient
    is scanned over the chord of the region and the sign changes of D - target are located by linear
    interpolation. The lowest-effort ones that clear the ground, at least two grid steps apart in the
    effort's own metric, are returned (at most `_STARTS`).
    """
    H, g, k = E.H, E.g, E.g.size
    h00, h0e, g0 = H[0, 0], H[0, 1:], g[0]
    S = H[1:, 1:] - np.outer(h0e, h0e) / h00
    q = g[1:] - h0e * g0 / h00
    e_c = -np.linalg.solve(S, q)
    rho = bound - (E.e0 - g0 * g0 / h00 + q @ e_c)
    if not rho > 0.0:
        return []
    n = _GRID_PER_AXIS[k]
    r = math.sqrt(rho)
    axis = np.linspace(-r, r, n)
    u = np.stack(np.meshgrid(*[axis] * (k - 1), indexing="ij"), axis=-1).reshape(-1, k - 1)
    u = u[np.einsum("ij,ij->i", u, u) < rho]
    e = e_c + np.linalg.solve(np.linalg.cholesky(S).T, u.T).T
    x_mid = -(e @ h0e + g0) / h00
    half = np.sqrt(np.maximum(rho - np.einsum("ij,ij->i", u, u), 0.0) / h00)
    x = x_mid[:, None] + half[:, None] * np.linspace(-1.0, 1.0, _GRID_ALONG_FIRST)
    d = D.along_first(e, x) - target
    gi, xi = np.nonzero((np.sign(d[:, :-1]) * np.sign(d[:, 1:]) <= 0) & (d[:, :-1] != d[:, 1:]))
    d0, d1 = d[gi, xi], d[gi, xi + 1]
    roots = x[gi, xi] - d0 * (x[gi, xi + 1] - x[gi, xi]) / (d1 - d0)
    cands = np.column_stack([roots, e[gi]])
    efforts = E(cands)
    order = np.argsort(efforts)
    whiten = np.linalg.cholesky(E.H).T  # c^T H c = |whiten c|^2
    spacing = 2.0 * (2.0 * r / (n - 1))
    starts: list[np.ndarray] = []
    for i in order[:100]:
        if efforts[i] >= bound or len(starts) == _STARTS:
            break
        c = cands[i]
        if any(np.linalg.norm(whiten @ (c - s)) < spacing for s in starts):
            continue
        G = clear.curves(c)[0]  # off D = target by the interpolation: its end points are not checked
        if all(curve[interior_minima_index(curve)].min(initial=np.inf) >= 0.0 for curve in G):
            starts.append(c)
    return starts


def minimise_effort(
    p: RobotParameters, make_poly: Callable[[np.ndarray], np.ndarray], order0: int, k: int, target: float,
    margin: float, T: float, p_theta1: float, theta1_0: float, com0: tuple[float, float], vcom0: tuple[float, float],
    bound: float, seeds: list[np.ndarray],
) -> list[tuple[float, float, np.ndarray]]:
    """Least-effort k bump coefficients with D(c) = target and every predicted height >= margin.

    The effort is a positive-definite quadratic in c (`EffortQuadratic`), so a plan better than
    ``bound`` [rad^2/s^3] (the best known) lies in an ellipsoid; SLSQP is started from the
    ``seeds`` and from `_grid_starts` over that ellipsoid, with the exact gradients of the effort and
    of D (Eq. 6) and, for the clearance, the lowest interior minima of the predicted heights'
    margins with their Jacobians (`ClearanceWithJacobian`). Each optimum then has D met to
    rounding by Newton steps in c_0 and is kept when the planner's own checks (`dynamic_phase`,
    `clearance_margins` on every sample) accept it.

    Returns the distinct accepted optima as (effort, clearance, c), possibly none.
    """
    from scipy.optimize import minimize

    base = make_poly(np.zeros(k))
    B = np.zeros((base.size, k))
    for i in range(k):
        b = bump(i, order0)
        B[:b.size, i] = b
    E = EffortQuadratic(base, B, T)
    D = DynamicPhaseWithGradient(p, p_theta1, T, base, B)
    clear = ClearanceWithJacobian(p, base, B, T, p_theta1, theta1_0, com0, vcom0, margin)
    memo: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def reduced(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = c.tobytes()
        if key not in memo:
            memo.clear()
            memo[key] = clear.reduced(c)
        return memo[key]

    constraints = [
        {"type": "eq", "fun": lambda c: D(c) - target, "jac": lambda c: D.gradient(c)[None, :]},
        {"type": "ineq", "fun": lambda c: reduced(c)[0], "jac": lambda c: reduced(c)[1]},
    ]
    scale = 1.0 / max(bound, 1e-300)
    out = []
    for c0 in list(seeds) + _grid_starts(E, D, clear, target, bound):
        res = minimize(lambda c: scale * E(c), np.asarray(c0, float), jac=lambda c: scale * E.gradient(c),
                       method="SLSQP", constraints=constraints, options={"maxiter": 100, "ftol": 1e-12})
        c = np.array(res.x, dtype=float)
        for _ in range(3):  # D = target to rounding, along c_0
            slope = D.gradient(c)[0]
            if slope == 0.0:
                break
            c[0] -= (D(c) - target) / slope
        poly = make_poly(c)
        cons, clearance = clearance_margins(p, poly, T, p_theta1, theta1_0, com0, vcom0, margin)
        accepted = abs(dynamic_phase(p, p_theta1, T, poly) - target) <= 1e-9 and cons.min() >= -1e-9
        if accepted and not any(np.allclose(c, other, rtol=1e-7, atol=1e-9) for _, _, other in out):
            out.append((effort(poly, T), clearance, c))
    return out
