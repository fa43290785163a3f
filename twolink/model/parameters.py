"""Robot parameters (SI units) and the constants of the paper's Eq. 5."""

from __future__ import annotations

from dataclasses import dataclass, asdict
from functools import cached_property

import numpy as np

#: Positions of the parameters in `RobotParameters.array` (the form the compiled kernels take).
M1, M2, M3, L1, L2, G, MU_S, MU_D = range(8)


@dataclass(frozen=True)
class RobotParameters:
    """Physical parameters of the two-link robot.

    Three point masses on two massless links: ``m1`` at the foot (free end of
    link 1), ``m2`` at the actuated joint, ``m3`` at the tip (free end of
    link 2). Defaults are the paper's Section 3 values.

    Attributes
    ----------
    m1, m2, m3 : float
        Masses of foot, joint and tip [kg].
    l1, l2 : float
        Lengths of link 1 (foot to joint) and link 2 (joint to tip) [m].
    g : float
        Gravitational acceleration [m/s^2].
    mu_s, mu_d : float
        Static and dynamic Coulomb friction coefficients of foot on ground [-].
    restitution : float
        Newton's coefficient of restitution e of the foot's normal velocity at touchdown,
        0 <= e < 1 [-] (`twolink.model.impact.impact_map`). The default, 0, is the paper's
        inelastic impact. Only the impact map (Python) uses it, so it is not in `array`.
    """

    m1: float = 2.0
    m2: float = 7.0
    m3: float = 7.0
    l1: float = 0.5
    l2: float = 0.75
    g: float = 9.8
    mu_s: float = 0.5
    mu_d: float = 0.4
    restitution: float = 0.0

    @property
    def total_mass(self) -> float:
        """m1 + m2 + m3 [kg]."""
        return self.m1 + self.m2 + self.m3

    @property
    def c1(self) -> float:
        """Eq. 5: c1 = m1 + m2 + m3."""
        return self.m1 + self.m2 + self.m3

    @property
    def c2(self) -> float:
        """Eq. 5: c2 = m1 (m2 + m3) l1^2."""
        return self.m1 * (self.m2 + self.m3) * self.l1**2

    @property
    def c3(self) -> float:
        """Eq. 5: c3 = m3 (m1 + m2) l2^2."""
        return self.m3 * (self.m1 + self.m2) * self.l2**2

    @property
    def c4(self) -> float:
        """Eq. 5: c4 = m1 m3 l1 l2."""
        return self.m1 * self.m3 * self.l1 * self.l2

    @property
    def zero_dynamics_inertia(self) -> float:
        """Eq. 3 denominator (m2 + m3) l1^2 - m3 l2^2 [kg m^2]; negative for the paper's values."""
        return (self.m2 + self.m3) * self.l1**2 - self.m3 * self.l2**2

    @cached_property
    def array(self) -> np.ndarray:
        """(m1, m2, m3, l1, l2, g, mu_s, mu_d) as a float array, indexed by `M1` ... `MU_D`.

        The compiled (numba) model functions take this array instead of the dataclass.
        """
        return np.array([self.m1, self.m2, self.m3, self.l1, self.l2, self.g, self.mu_s, self.mu_d], dtype=float)

    def as_dict(self) -> dict[str, float]:
        """The parameters by name; ``restitution`` only when it is not 0.

        Runs saved before the coefficient existed (every one of them inelastic) list the other
        eight parameters; leaving the paper's 0 out keeps their summaries and datasets what a
        run with the same parameters writes today (as the spec's ``HASH_NEUTRAL_DEFAULTS``
        keeps their spec_hash), so a saved run still agrees with its spec.
        """
        out = asdict(self)
        if out["restitution"] == 0.0:
            del out["restitution"]
        return out
