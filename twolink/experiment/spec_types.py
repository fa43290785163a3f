"""The value types of the spec's fields: bounded SI numbers, angles, counts and flags; `FieldProblems`.

Each type is an ``Annotated`` pydantic type with its unit in a comment and its bounds: far beyond
any two-link robot, yet safe from floating-point overflow in the model. A boolean is never taken
for a number (`not_bool`); an angle is a number or an expression in ``pi``
(`twolink.experiment.expressions.parse_angle`). `FieldProblems` is what a model validator raises
for problems at several keys. The spec models themselves are in `twolink.experiment.spec`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import AfterValidator, BeforeValidator, Field

from .expressions import parse_angle

__all__ = [
    "Amplitude",
    "Angle",
    "Count",
    "FieldProblems",
    "Flag",
    "Friction",
    "Gain",
    "Gravity",
    "Length",
    "Mass",
    "Negative",
    "NonNegative",
    "Pole",
    "Position",
    "Positive",
    "Rate",
    "Real",
    "Restitution",
    "Torque",
    "not_bool",
]


class FieldProblems(ValueError):
    """Validation problems found by a model validator, each with a relative key path.

    Parameters
    ----------
    problems : list of (str, str)
        ``(key_path, message)`` pairs; ``key_path`` is dotted and relative to the model
        that raised (``""`` for the model itself).
    """

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(f"{k}: {m}" if k else m for k, m in self.problems))


def not_bool(value: Any) -> Any:
    """``value`` unchanged, unless it is a boolean (which pydantic would take for 1 or 0)."""
    if isinstance(value, bool):
        raise ValueError(f"must be a number, not a boolean ({str(value).lower()})")
    return value


def _amplitude_range(value: float) -> float:
    if not 0.0 <= value < math.pi:
        raise ValueError(f"must be in [0, pi) (got {value:g})")
    return value


Angle = Annotated[float, BeforeValidator(parse_angle)]
"""An angle [rad]: a number or an expression in ``pi``."""
def _restitution_range(value: float) -> float:
    if not 0.0 <= value < 1.0:
        raise ValueError(f"must be in [0, 1) (got {value:g}; 0 is the paper's inelastic impact, 1 a perfectly "
                         "elastic one that never stops bouncing)")
    return value


Amplitude = Annotated[Angle, AfterValidator(_amplitude_range)]
Real = Annotated[float, BeforeValidator(not_bool), Field(allow_inf_nan=False)]
Positive = Annotated[Real, Field(gt=0)]
NonNegative = Annotated[Real, Field(ge=0)]
Negative = Annotated[Real, Field(lt=0)]
# Physical magnitudes [SI]: far beyond any two-link robot, yet safe from floating-point overflow
# in the model (l1 = 1e300 overflowed l1**2 inside validation; m2 = m3 = 1e-300 divided by zero).
Mass = Annotated[Positive, Field(ge=1e-6, le=1e6)]                 # [kg]
Length = Annotated[Positive, Field(ge=1e-6, le=1e3)]               # [m]
Gravity = Annotated[Positive, Field(ge=1e-6, le=1e3)]              # [m/s^2]
Friction = Annotated[NonNegative, Field(le=100)]                  # [-]
Restitution = Annotated[Real, AfterValidator(_restitution_range)]  # [-]
Position = Annotated[Real, Field(ge=-1e6, le=1e6)]                 # [m]
Rate = Annotated[Real, Field(ge=-1e6, le=1e6)]                     # [m/s, rad/s]
Torque = Annotated[Real, Field(ge=-1e9, le=1e9)]                   # [N m]
Gain = Annotated[Positive, Field(le=1e6)]                          # [1/s, 1/s^2]
Pole = Annotated[Negative, Field(ge=-1e6)]                         # [1/s]
Count = Annotated[int, BeforeValidator(not_bool), Field(ge=1)]
Flag = Annotated[bool, Field(strict=True)]
