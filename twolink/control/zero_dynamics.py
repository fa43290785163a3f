"""Zero dynamics of the stance controller: the pendulum of Eqs. 1-4 and its closed orbits.

On the constraint 2 theta1 + theta2 = phi (Eq. 1) with its rate zero (Eq. 2), the pinned
robot reduces to (Eqs. 3-4, with the sign of Eq. 4 corrected, see ``shared/notes/model.md``)

    I theta1'' = A sin(theta1) + B sin(theta1 - phi),
    I = (m2 + m3) l1^2 - m3 l2^2,  A = (m2 + m3) g l1,  B = m3 g l2.

The right-hand side equals R sin(theta1 - theta1_e), so with I < 0 (the paper's masses)
theta1 - theta1_e is an exact pendulum of natural frequency omega0 = sqrt(R / |I|) about
the standing equilibrium theta1_e, whose centre of mass is straight above the foot.
Orbits are written in closed form with Jacobi elliptic functions (`twolink.control.elliptic`,
the same functions the compiled regulator evaluates).

Orbit parameters: ``amplitude`` is the largest deviation of theta1 from theta1_e [rad]
(0 <= amplitude < pi; pi is the separatrix); ``phase`` is the orbit's phase at t = 0 [rad]
with 2 pi one period and 0 the instant theta1 is at its maximum theta1_e + amplitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.kinematics import heights
from ..model.parameters import RobotParameters
from .elliptic import ellipj, ellipk


class OrbitError(ValueError):
    """The requested orbit does not exist (unstable zero dynamics, separatrix, under ground)."""


@dataclass(frozen=True)
class Equilibrium:
    """Standing equilibrium of the zero dynamics for a given phi.

    Attributes
    ----------
    phi : float
        Constraint constant of Eq. 1 [rad].
    theta1, theta2 : float
        Equilibrium angles [rad]; theta2 = phi - 2 theta1.
    R : float
        Amplitude of the combined sine of Eq. 4 [N m].
    inertia : float
        Eq. 3 denominator I [kg m^2].
    slope : float
        d(Eq. 4 right-hand side)/d theta1 at the equilibrium [N m/rad]: +R or -R.
    """

    phi: float
    theta1: float
    theta2: float
    R: float
    inertia: float
    slope: float

    @property
    def is_centre(self) -> bool:
        """True when the zero dynamics oscillate about this equilibrium (slope / I < 0)."""
        return self.inertia != 0.0 and self.slope / self.inertia < 0.0

    @property
    def omega0(self) -> float:
        """Small-oscillation angular frequency sqrt(-slope / I) = sqrt(R / |I|) [rad/s] of a centre."""
        return math.sqrt(abs(self.slope / self.inertia))

    def state(self, x: float = 0.0) -> np.ndarray:
        """Full 8-state of the robot standing at this equilibrium with the foot at x."""
        return np.array([x, 0.0, self.theta1, self.theta2, 0.0, 0.0, 0.0, 0.0])


def eq4_rhs(p: RobotParameters, phi: float, theta1: float | np.ndarray) -> float | np.ndarray:
    """Eq. 4 (sign corrected): dp_theta1/dt = (m2+m3) g l1 sin th1 + m3 g l2 sin(th1 - phi) [N m]."""
    return (p.m2 + p.m3) * p.g * p.l1 * np.sin(theta1) + p.m3 * p.g * p.l2 * np.sin(theta1 - phi)


def equilibrium(p: RobotParameters, phi: float) -> Equilibrium:
    """Standing equilibrium of Eqs. 3-4 for ``phi``: the root of Eq. 4 with the centre of mass above the foot.

    Eq. 4's right-hand side is R sin(theta1 - theta1_e); of its two roots theta1_e and
    theta1_e + pi the one with the centre of mass higher is returned.
    """
    a = (p.m2 + p.m3) * p.g * p.l1
    b = p.m3 * p.g * p.l2
    c, s = a + b * math.cos(phi), b * math.sin(phi)
    R = math.hypot(c, s)
    if R == 0.0:
        raise OrbitError(f"phi = {phi:g}: every theta1 balances (degenerate parameters)")
    best = None
    for th1, slope in ((math.atan2(s, c), R), (math.atan2(s, c) + math.pi, -R)):
        th1 = math.remainder(th1, 2 * math.pi)
        th2 = phi - 2 * th1
        q = np.array([0.0, 0.0, th1, th2])
        _, yj, yt = heights(p, q)
        y_com = (p.m2 * yj + p.m3 * yt) / p.total_mass
        if best is None or y_com > best[0]:
            best = (y_com, th1, th2, slope)
    assert best is not None
    return Equilibrium(phi, best[1], best[2], R, p.zero_dynamics_inertia, best[3])


@dataclass(frozen=True)
class Orbit:
    """A closed orbit of the zero dynamics (Eqs. 1-4), periodic in time.

    Build with `make_orbit`. ``state(t)`` returns w(t) = (theta1, theta2, dtheta1, dtheta2).
    """

    params: RobotParameters
    equilibrium: Equilibrium
    amplitude: float
    phase: float

    @property
    def phi(self) -> float:
        return self.equilibrium.phi

    @property
    def k(self) -> float:
        """Elliptic modulus sin(amplitude / 2)."""
        return math.sin(0.5 * self.amplitude)

    @property
    def quarter(self) -> float:
        """Complete elliptic integral K(k^2)."""
        return ellipk(self.k**2)

    @property
    def period(self) -> float:
        """Period 4 K(k^2) / omega0 [s] (2 pi / omega0 for a vanishing amplitude)."""
        return 4.0 * self.quarter / self.equilibrium.omega0

    def _argument(self, t: np.ndarray | float) -> np.ndarray:
        K = self.quarter
        return self.equilibrium.omega0 * np.asarray(t, dtype=float) + K + self.phase / (2 * math.pi) * 4 * K

    def _sn_cn(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        u = self._argument(t)
        m = self.k**2
        # one time: the compiled kernel; many: the same function on the array
        sn, cn, _, _ = ellipj(float(u), m) if u.ndim == 0 else ellipj.py_func(u, m)
        return np.asarray(sn), np.asarray(cn)

    def theta1(self, t: np.ndarray | float) -> np.ndarray:
        """theta1 along the orbit [rad]."""
        sn, _ = self._sn_cn(t)
        return self.equilibrium.theta1 + 2.0 * np.arcsin(self.k * sn)

    def state(self, t: np.ndarray | float) -> np.ndarray:
        """w(t) = (theta1, theta2, dtheta1, dtheta2) [rad, rad/s]; shape (4,) or (4, N)."""
        sn, cn = self._sn_cn(t)
        th1 = self.equilibrium.theta1 + 2.0 * np.arcsin(self.k * sn)
        w1 = 2.0 * self.k * self.equilibrium.omega0 * cn
        return np.array([th1, self.phi - 2.0 * th1, w1, -2.0 * w1])

    def full_state(self, t: float, x: float = 0.0) -> np.ndarray:
        """8-state of the pinned robot on the orbit at t with the foot at x."""
        w = self.state(t)
        return np.array([x, 0.0, w[0], w[1], 0.0, 0.0, w[2], w[3]])

    def min_heights(self, samples: int = 721) -> tuple[float, float]:
        """Lowest heights of joint and tip over the orbit [m] (foot pinned at y = 0)."""
        th1 = self.equilibrium.theta1 + np.linspace(-self.amplitude, self.amplitude, samples)
        q = np.array([np.zeros_like(th1), np.zeros_like(th1), th1, self.phi - 2 * th1])
        _, yj, yt = heights(self.params, q)
        return float(np.min(yj)), float(np.min(yt))


def make_orbit(
    p: RobotParameters, phi: float, amplitude: float, phase: float = 0.0, allow_under_ground: bool = False
) -> Orbit:
    """The orbit of Eqs. 1-4 about the standing equilibrium of ``phi``.

    Raises `OrbitError` when the zero dynamics do not oscillate (I >= 0), when the
    amplitude is at or beyond the separatrix (no closed orbit), or, unless
    ``allow_under_ground``, when following the whole orbit with the foot pinned would put
    the joint or the tip under the ground. A hopping reference may be such an orbit: the
    robot takes off before it reaches the low part (check `Orbit.min_heights`).
    """
    eq = equilibrium(p, phi)
    if not eq.is_centre:
        raise OrbitError(
            f"zero dynamics have no closed orbits about the standing equilibrium: "
            f"I = (m2+m3) l1^2 - m3 l2^2 = {eq.inertia:.4g} kg m^2 and the slope of Eq. 4 there is "
            f"{eq.slope:.4g} N m/rad, so the equilibrium is a saddle"
        )
    if not 0.0 <= amplitude < math.pi:
        raise OrbitError(f"amplitude {amplitude:g} rad has no closed orbit (need 0 <= amplitude < pi)")
    orbit = Orbit(p, eq, float(amplitude), float(phase))
    yj, yt = orbit.min_heights()
    if min(yj, yt) <= 0.0 and not allow_under_ground:
        which = "joint" if yj <= yt else "tip"
        raise OrbitError(
            f"amplitude {amplitude:g} rad puts the {which} under the ground (lowest height {min(yj, yt):.3g} m)"
        )
    return orbit
