"""Impact map for touchdown: an instantaneous inelastic collision of the foot with the ground.

References
----------
.. [1] Paper Section 3: "Impact was modeled as an instantaneous inelastic collision.
       Included was the possibility for the foot to instantaneously start sliding upon
       impact if the impulsive constraint forces were outside the friction cone."
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import mass_matrix_and_bias
from .parameters import RobotParameters
from .state import Mode


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of the impact map.

    Attributes
    ----------
    state : ndarray
        Post-impact state (positions unchanged, foot dy = 0).
    impulse : tuple of float
        Ground impulse (Lx, Ly) on the foot [N s].
    mode : Mode
        ``STANCE`` when the foot sticks, ``SLIDE`` when it slides from the impact.
    direction : int
        Slip direction after the impact (0 when sticking).
    """

    state: np.ndarray
    impulse: tuple[float, float]
    mode: Mode
    direction: int


def impact_map(p: RobotParameters, state: np.ndarray) -> ImpactResult:
    """Inelastic foot impact with Coulomb friction.

    The impulse Lambda at the foot changes the velocities by M^{-1} J^T Lambda with
    J = [I_2, 0]. Sticking (foot velocity zero afterwards) needs
    Lambda = -W^{-1} v_foot with W = J M^{-1} J^T; it is accepted when it lies in the
    static cone |Lx| <= mu_s Ly. Otherwise the foot slides from the impact: Ly makes the
    vertical foot velocity zero and Lx = -mu_d Ly s opposes the slip direction
    s = -sign(Lx_stick).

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

    Kinetic energy never increases: both impulses do non-positive work.

    This is an algebraic impact law with one friction direction for the whole collision,
    as the paper describes; it does not resolve slip that stops or reverses *during* the
    collision (Routh's or Stronge's incremental treatment), which matters only for a foot
    landing with a large sideways velocity.

    Raises
    ------
    ValueError
        When mu_d > mu_s (dynamic friction above static friction is not Coulomb friction).
    """
    if p.mu_d > p.mu_s:
        raise ValueError(f"impact_map needs mu_d <= mu_s (got mu_d = {p.mu_d:g}, mu_s = {p.mu_s:g})")
    M, _ = mass_matrix_and_bias(p, state)
    Minv = np.linalg.inv(M)
    W = Minv[0:2, 0:2]
    v_foot = state[4:6]
    stick = -np.linalg.solve(W, v_foot)
    post = state.copy()
    if stick[1] >= 0.0 and abs(stick[0]) <= p.mu_s * stick[1]:
        post[4:8] = state[4:8] + Minv[:, 0:2] @ stick
        post[4:6] = 0.0
        return ImpactResult(post, (float(stick[0]), float(stick[1])), Mode.STANCE, 0)
    s = -1 if stick[0] > 0 else 1
    direction_vec = np.array([-p.mu_d * s, 1.0])
    ly = -v_foot[1] / float(W[1] @ direction_vec)
    impulse = direction_vec * ly
    post[4:8] = state[4:8] + Minv[:, 0:2] @ impulse
    post[5] = 0.0
    return ImpactResult(post, (float(impulse[0]), float(impulse[1])), Mode.SLIDE, s)
