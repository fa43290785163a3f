"""Impact map for touchdown: an instantaneous collision of the foot with the ground, with Coulomb
friction and Newton's restitution of the foot's normal velocity (0: the paper's inelastic impact).

References
----------
.. [1] Paper Section 3: "Impact was modeled as an instantaneous inelastic collision.
       Included was the possibility for the foot to instantaneously start sliding upon
       impact if the impulsive constraint forces were outside the friction cone."
.. [2] T. R. Kane, D. A. Levinson, "Energy-momentum relations for an impacting body" (1985) and
       W. J. Stronge, "Rigid body collisions with friction" (Proc. R. Soc. A, 1990): Newton's
       kinematic restitution with friction can create energy (a double pendulum striking a rough
       surface).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import mass_matrix_and_bias
from .parameters import RobotParameters
from .state import Mode

#: Kinetic energy an impact may gain to rounding, relative to the pre-impact kinetic energy.
ENERGY_RTOL = 1e-12
#: Bisection steps on the coefficient when Newton's law would create energy (2^-60 of e).
_BISECTIONS = 60


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of the impact map.

    Attributes
    ----------
    state : ndarray
        Post-impact state (positions unchanged, foot dy = -e dy_pre: 0 for the inelastic impact).
    impulse : tuple of float
        Ground impulse (Lx, Ly) on the foot [N s].
    mode : Mode
        ``STANCE`` when the foot sticks, ``SLIDE`` when it slides from the impact, ``FLIGHT``
        when it bounces (e > 0: the foot leaves the ground at dy = -e dy_pre > 0).
    direction : int
        Slip direction of the friction impulse (0 when the impulse sticks: the foot's tangential
        velocity is zero afterwards; a bounce keeps it, so 0 or +-1 with ``FLIGHT`` too).
    restitution : float
        The coefficient applied: the robot's ``restitution``, or less where Newton's law would
        have created kinetic energy (see `impact_map`).
    """

    state: np.ndarray
    impulse: tuple[float, float]
    mode: Mode
    direction: int
    restitution: float = 0.0


def _newton_impact(p: RobotParameters, state: np.ndarray, Minv: np.ndarray, e: float) -> ImpactResult:
    """The impact with coefficient ``e`` (equations in `impact_map`)."""
    W = Minv[0:2, 0:2]
    v_foot = state[4:6]
    shifted = np.array([v_foot[0], (1.0 + e) * v_foot[1]])  # exactly v_foot for e = 0
    stick = -np.linalg.solve(W, shifted)
    post = state.copy()
    rebound = e * -v_foot[1] if v_foot[1] < 0.0 else 0.0  # +0.0 for e = 0; only a foot moving down bounces
    if stick[1] >= 0.0 and abs(stick[0]) <= p.mu_s * stick[1]:
        post[4:8] = state[4:8] + Minv[:, 0:2] @ stick
        post[4] = 0.0
        post[5] = rebound
        mode = Mode.FLIGHT if rebound > 0.0 else Mode.STANCE
        return ImpactResult(post, (float(stick[0]), float(stick[1])), mode, 0, e)
    s = -1 if stick[0] > 0 else 1
    direction_vec = np.array([-p.mu_d * s, 1.0])
    ly = -shifted[1] / float(W[1] @ direction_vec)
    impulse = direction_vec * ly
    post[4:8] = state[4:8] + Minv[:, 0:2] @ impulse
    post[5] = rebound
    mode = Mode.FLIGHT if rebound > 0.0 else Mode.SLIDE
    return ImpactResult(post, (float(impulse[0]), float(impulse[1])), mode, s, e)


def impact_map(p: RobotParameters, state: np.ndarray) -> ImpactResult:
    """Foot impact with Coulomb friction and Newton's restitution e = ``p.restitution``.

    The impulse Lambda at the foot changes the velocities by M^{-1} J^T Lambda with
    J = [I_2, 0], so the foot's velocity by W Lambda, W = J M^{-1} J^T. Newton's law on the
    normal: the foot leaves with v+_y = -e v_y (v = (v_x, v_y) before, v_y < 0). Sticking (the
    tangential velocity zero afterwards, v+ = (0, -e v_y)) needs

        Lambda_stick = W^{-1} (v+ - v) = -W^{-1} v~,    v~ = (v_x, (1 + e) v_y);

    it is accepted when it lies in the static cone |Lx| <= mu_s Ly. Otherwise the foot slides
    from the impact: Lx = -mu_d Ly s opposes the slip direction s = -sign(Lx_stick), and Ly makes
    v+_y = -e v_y, i.e. (W Lambda)_y = -(1 + e) v_y:

        Ly = -(1 + e) v_y / (W_yx (-mu_d s) + W_yy).

    Both are the inelastic impact's equations for the foot velocity v~: v+ - (0, -e v_y) =
    v~ + W Lambda, so the post-impact velocity relative to the rebound (0, -e v_y) is that of an
    inelastic impact of v~. What follows, shown for e = 0, holds for v~ (v~_y < 0 as v_y < 0),
    hence for every e. For e = 0 the foot stays on the ground (``STANCE`` or ``SLIDE``); for
    e > 0 it bounces (``FLIGHT``), its tangential velocity zero or slipping along s.

    The sliding impulse always has Ly > 0 and leaves the foot slipping along s (so no
    fallback for a reversed slip is needed). Write K = W^{-1}, a = |Lx_stick|, b = Ly_stick,
    k = s K_10 / K_00. The post-impact foot velocity is W (Lambda - Lambda_stick) = (v+_x, 0),
    so Lambda - Lambda_stick = v+_x K e_x, which gives

        s v+_x = (a - mu_d Ly) / K_00,    Ly = (b + k a) / (1 + k mu_d),

    and a foot moving down (v_y < 0) means b + k a > 0. If 1 + k mu_d <= 0, then k < 0 and
    b > |k| a >= a / mu_d >= a / mu_s: the sticking impulse is inside the cone, so the slide
    branch is not reached. Hence in the slide branch 1 + k mu_d > 0 and Ly > 0, and a reversed
    slip (s v+_x <= 0) would need a <= mu_d b, which contradicts a > mu_s b >= mu_d b (or
    b < 0). This needs mu_d <= mu_s, which is therefore required.

    Energy. The kinetic energy changes by Lambda . (v + v+) / 2 (exactly: the velocities are
    linear in the impulse). For e = 0 a sticking impact loses v^T K v / 2 >= 0, and a sliding
    one loses energy to the normal impulse (Ly v_y / 2 < 0) and, where the slip keeps its
    direction through the impact (s v_x >= 0), to friction; `tests/test_impact.py` checks that
    no inelastic impact gains energy. For e > 0 Newton's kinematic law with friction is not
    energetically consistent everywhere [2]: a sticking impact changes the energy by
    (e^2 K_yy v_y^2 - v^T K v) / 2, which is positive for some v_x as soon as
    e^2 > 1 - K_xy^2 / (K_xx K_yy), i.e. where the foot's normal and tangential motions are
    coupled (a leaning robot; for the paper's robot from e = 0.63 in its most coupled
    configuration, lower on other robots).
    Where the impact with e would gain more than `ENERGY_RTOL` of the kinetic energy, the map
    applies a smaller coefficient, found by bisection between 0 (no gain) and e, at which it
    gains none; ``restitution`` of the result says which. Where the foot's normal and
    tangential motions decouple (K_xy = 0: the straight, upright robot) the energy change is
    -(1 - e^2) K_yy v_y^2 / 2 - K_xx v_x^2 / 2 (sticking) and the coefficient is always e.

    This is an algebraic impact law with one friction direction for the whole collision,
    as the paper describes; it does not resolve slip that stops or reverses *during* the
    collision (Routh's or Stronge's incremental treatment), which matters only for a foot
    landing with a large sideways velocity.

    Raises
    ------
    ValueError
        When mu_d > mu_s (dynamic friction above static friction is not Coulomb friction), or
        when the restitution is outside [0, 1).
    """
    if p.mu_d > p.mu_s:
        raise ValueError(f"impact_map needs mu_d <= mu_s (got mu_d = {p.mu_d:g}, mu_s = {p.mu_s:g})")
    e = p.restitution
    if not 0.0 <= e < 1.0:
        raise ValueError(f"impact_map needs 0 <= restitution < 1 (got {e:g})")
    M, _ = mass_matrix_and_bias(p, state)
    Minv = np.linalg.inv(M)
    result = _newton_impact(p, state, Minv, e)
    if e == 0.0:
        return result

    def gain(r: ImpactResult) -> float:
        qd0, qd1 = state[4:8], r.state[4:8]
        return 0.5 * float(qd1 @ M @ qd1 - qd0 @ M @ qd0)

    allowed = ENERGY_RTOL * 0.5 * float(state[4:8] @ M @ state[4:8])
    if gain(result) <= allowed:
        return result
    lo, hi = 0.0, e  # gain(lo) <= allowed < gain(hi)
    low = _newton_impact(p, state, Minv, lo)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        trial = _newton_impact(p, state, Minv, mid)
        if gain(trial) <= allowed:
            lo, low = mid, trial
        else:
            hi = mid
    return low
