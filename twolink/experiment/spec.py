"""Pydantic models of the YAML experiment spec (format: ``docs/spec-format.md``).

Every model forbids unknown keys and is frozen. Units are SI: m, kg, s, rad, N m; the fields'
value types and their bounds are in `twolink.experiment.spec_types`.
Angle fields accept a number or a small arithmetic expression in ``pi``
(``pi - 0.5``, ``-2*pi/3``), evaluated by `parse_angle` (`twolink.experiment.expressions`)
without ``eval``.

Checks that involve several fields raise `FieldProblems`, a ``ValueError`` that
carries the key path of each problem relative to the model that raised it, so the
loader can report ``initial.theta1`` rather than just ``initial``.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ..model.parameters import RobotParameters
from ..model.state import make_state
from . import registry
from .expectations import check_value
from .expressions import parse_angle
from .spec_types import (
    Amplitude,
    Angle,
    Count,
    FieldProblems,
    Flag,
    Friction,
    Gain,
    Gravity,
    Length,
    Mass,
    NonNegative,
    Pole,
    Position,
    Positive,
    Rate,
    Real,
    Restitution,
    Torque,
    not_bool,
)

__all__ = [
    "AnalysisSpec",
    "Angle",
    "ConstantControllerSpec",
    "ControllerSpec",
    "Expectation",
    "ExperimentSpec",
    "FieldProblems",
    "FlightSpec",
    "GaitSearchSpec",
    "GaitSpec",
    "HopControllerSpec",
    "InitialSpec",
    "OrbitSpec",
    "OutputsSpec",
    "RegulatorControllerSpec",
    "ReturnMapSpec",
    "RobotSpec",
    "ScanSpec",
    "SimulationSpec",
    "SweepSpec",
    "ZeroControllerSpec",
    "parse_angle",
    "CONTROLLER_TYPES",
    "DEFAULT_MAX_RHS_EVALS",
    "DEFAULT_MAX_SAMPLES",
    "MAX_NAME_LENGTH",
    "MAX_RHS_EVALS_LIMIT",
    "MAX_SAMPLES_LIMIT",
    "MIN_ATOL",
    "MIN_RTOL",
    "SWEEP_FORBIDDEN_ROOTS",
]


class _Spec(BaseModel):
    """Base of all spec models: unknown keys rejected, instances frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


# --------------------------------------------------------------------------- robot


_PAPER = RobotParameters()  # the defaults live in one place: the model's parameters


class RobotSpec(_Spec):
    """Physical parameters; defaults are the paper's Section 3 values.

    Masses [kg], lengths [m], ``g`` [m/s^2], friction coefficients [-], the foot's coefficient of
    restitution [-] (0: the paper's inelastic impact; `twolink.model.impact.impact_map`).
    """

    m1: Mass = _PAPER.m1
    m2: Mass = _PAPER.m2
    m3: Mass = _PAPER.m3
    l1: Length = _PAPER.l1
    l2: Length = _PAPER.l2
    g: Gravity = _PAPER.g
    mu_s: Friction = _PAPER.mu_s
    mu_d: Friction = _PAPER.mu_d
    restitution: Restitution = _PAPER.restitution

    @model_validator(mode="after")
    def _friction_order(self) -> RobotSpec:
        if self.mu_d > self.mu_s:
            raise FieldProblems(
                [("mu_d", f"must be <= mu_s (got mu_d={self.mu_d:g} > mu_s={self.mu_s:g})")]
            )
        return self

    def to_parameters(self) -> RobotParameters:
        """Return the model's `RobotParameters`."""
        return RobotParameters(**self.model_dump())


# --------------------------------------------------------------------------- initial state


class InitialSpec(_Spec):
    """Initial state: foot position [m], angles [rad] and rates [m/s, rad/s].

    ``on_orbit: true`` starts on the controller's reference orbit at t = 0 (foot at x, y = 0).
    Either ``equilibrium: true`` (the standing equilibrium of ``controller.phi``; no
    ``theta1``/``theta2``) or both ``theta1`` and ``theta2``.
    """

    equilibrium: Flag = False
    on_orbit: Flag = False
    x: Position = 0.0
    y: Annotated[NonNegative, Field(le=1e6)] = 0.0
    theta1: Angle | None = None
    theta2: Angle | None = None
    dx: Rate = 0.0
    dy: Rate = 0.0
    dtheta1: Rate = 0.0
    dtheta2: Rate = 0.0

    @model_validator(mode="after")
    def _angles_or_equilibrium(self) -> InitialSpec:
        given = [k for k in ("theta1", "theta2") if getattr(self, k) is not None]
        if self.equilibrium and self.on_orbit:
            raise FieldProblems([("on_orbit", "must not be true together with equilibrium: true")])
        preset = "equilibrium" if self.equilibrium else "on_orbit" if self.on_orbit else None
        if preset and given:
            raise FieldProblems(
                [(k, f"must not be given with {preset}: true") for k in given]
            )
        if not preset and len(given) < 2:
            missing = [k for k in ("theta1", "theta2") if k not in given]
            raise FieldProblems(
                [(k, "required unless equilibrium: true or on_orbit: true") for k in missing]
            )
        return self

    @property
    def preset(self) -> bool:
        """True when the state comes from the controller (equilibrium or orbit)."""
        return self.equilibrium or self.on_orbit

    def state(self) -> np.ndarray | None:
        """The 8-vector state for explicit angles (``None`` for ``equilibrium``/``on_orbit``)."""
        if self.preset:
            return None
        return make_state(
            self.x, self.y, self.theta1, self.theta2,
            self.dx, self.dy, self.dtheta1, self.dtheta2,
        )


# --------------------------------------------------------------------------- controllers


class OrbitSpec(_Spec):
    """Reference orbit of the zero dynamics [rad]."""

    amplitude: Amplitude = 0.2
    phase: Angle = 0.0
    allow_under_ground: Flag = False


class FlightSpec(_Spec):
    """Flight planner (Eq. 6) and computed-torque tracker settings."""

    n_max: Count = 3
    alpha1: Gain = 10.0
    alpha2: Gain = 25.0
    coefficients: Annotated[int, BeforeValidator(not_bool), Field(ge=1, le=4)] = 1
    min_clearance: NonNegative = 0.01


class ZeroControllerSpec(_Spec):
    """u = 0: the passive robot."""

    type: Literal["zero"]


class ConstantControllerSpec(_Spec):
    """u = ``torque`` [N m] at all times."""

    type: Literal["constant"]
    torque: Torque = 0.0


def _four_poles(poles: list[float]) -> list[float]:
    if len(poles) != 4:
        raise ValueError(f"must be exactly 4 poles (got {len(poles)})")
    return poles


def _default_poles() -> list[float]:
    return [-5.0, -5.0, -5.0, -5.0]


class RegulatorControllerSpec(_Spec):
    """Stance regulator of Section 2.1 on the constraint 2 theta1 + theta2 = phi."""

    type: Literal["regulator"]
    phi: Angle = math.pi - 0.5
    orbit: OrbitSpec = Field(default_factory=OrbitSpec)
    poles: Annotated[list[Pole], AfterValidator(_four_poles)] = Field(
        default_factory=_default_poles
    )
    torque_limit: Annotated[Positive, Field(le=1e9)] | None = None
    singular_tol: Positive = 1.0e-6


def _rejoin(value: Any) -> Any:
    if value in ("nearest", "predictive"):
        return value
    return parse_angle(value)


class GaitSpec(_Spec):
    """Repeated hops (``controller.gait``): ``hops`` cycles, repeated by ``mode``.

    ``rest``: recover toward the equilibrium for ``rest_time`` [s], then excite again (the
    paper's way); ``continuous``: rejoin the exciting orbit at the landing, at the phase
    ``rejoin`` (``nearest``, ``predictive``: chosen at each landing by simulating the next cycle
    from each of 36 phases, or a fixed orbit phase [rad]).
    """

    mode: Literal["rest", "continuous"] = "rest"
    hops: Annotated[Count, Field(le=1000)] = 8
    rest_time: Annotated[NonNegative, Field(le=1e3)] = 2.0
    rejoin: Annotated[Union[Literal["nearest", "predictive"], float], BeforeValidator(_rejoin)] = "nearest"


class HopControllerSpec(RegulatorControllerSpec):
    """Stance regulator plus the flight planner and tracker of Section 2.2 (and a gait of several hops)."""

    type: Literal["hop"]  # type: ignore[assignment]
    flight: FlightSpec = Field(default_factory=FlightSpec)
    recovery_time: NonNegative = 0.0
    excitation_time: NonNegative = 0.0
    gait: GaitSpec | None = None


#: Keys added to the spec after results were committed, with the default that reproduces the earlier
#: behaviour: a spec leaving one at that default has the spec_hash it had before the key existed (so
#: the committed reports, ``batch --compare``, still match it); any other value is hashed.
HASH_NEUTRAL_DEFAULTS: dict[str, Any] = {"controller.excitation_time": 0.0, "robot.restitution": 0.0}


ControllerSpec = Annotated[
    Union[ZeroControllerSpec, ConstantControllerSpec, RegulatorControllerSpec, HopControllerSpec],
    Field(discriminator="type"),
]
CONTROLLER_TYPES: dict[str, type[_Spec]] = {
    "zero": ZeroControllerSpec,
    "constant": ConstantControllerSpec,
    "regulator": RegulatorControllerSpec,
    "hop": HopControllerSpec,
}


# --------------------------------------------------------------------------- simulation


#: Smallest ``simulation.rtol``: 100 machine epsilons (2.2e-14). Double precision carries about
#: 16 digits and an error estimate needs a few of them; scipy's ``solve_ivp`` silently raises a
#: smaller rtol to this value, so a smaller one would be a tolerance the run does not honour.
MIN_RTOL = 100.0 * float(np.finfo(float).eps)
#: Smallest ``simulation.atol`` [state units: m, rad, m/s, rad/s]. The state is of order 1 in
#: SI units; far below its roundoff the error test of a component near zero cannot be met and
#: the step size collapses (the hop ends ``integration_failed`` at atol = 1e-100, 1e-200).
MIN_ATOL = 1.0e-20
#: Default of ``simulation.max_samples``. The output holds about 1.1 kB per sample (trajectory,
#: dataset table, recording and figures together; measured with 5e5 samples), so the default
#: keeps output memory near 110 MB.
DEFAULT_MAX_SAMPLES = 100_000
#: Largest ``simulation.max_samples`` accepted: about 330 MB of output memory.
MAX_SAMPLES_LIMIT = 300_000
#: Default of ``simulation.max_rhs_evals``: 100 times what the largest committed experiment
#: needs (the slide and the points of the hop sweep need under 20 000); the same default as
#: the simulator's own ``SimulationOptions.max_rhs_evals`` (branch compiled-sim).
DEFAULT_MAX_RHS_EVALS = 2_000_000
#: Largest ``simulation.max_rhs_evals`` accepted.
MAX_RHS_EVALS_LIMIT = 1_000_000_000


class SimulationSpec(_Spec):
    """Integrator settings: times [s], tolerances, output ``sample_rate`` [Hz] and budgets.

    ``max_samples`` bounds the output grid (``t_final * sample_rate + 1`` samples; two more
    per event are added by the simulator); ``max_rhs_evals`` and ``max_wall_time`` [s] bound
    the work of one run (exceeding either ends it with outcome ``budget_exceeded``).
    """

    t_final: Positive = 5.0
    rtol: Positive = 1.0e-9
    atol: Positive = 1.0e-10
    max_step: Positive | None = 0.01
    sample_rate: Positive = 200.0
    method: Literal["compiled", "RK45", "DOP853", "RK23"] = "compiled"
    max_samples: Annotated[Count, Field(le=MAX_SAMPLES_LIMIT)] = DEFAULT_MAX_SAMPLES
    max_rhs_evals: Annotated[Count, Field(le=MAX_RHS_EVALS_LIMIT)] = DEFAULT_MAX_RHS_EVALS
    max_wall_time: Positive | None = None

    @model_validator(mode="after")
    def _honourable(self) -> SimulationSpec:
        problems: list[tuple[str, str]] = []
        if self.rtol < MIN_RTOL:
            problems.append(("rtol", f"must be >= {MIN_RTOL:.3g} (got {self.rtol:g}): double precision cannot "
                                     f"honour a smaller relative tolerance (scipy would silently use {MIN_RTOL:.3g})"))
        elif self.rtol >= 1.0:
            problems.append(("rtol", f"must be < 1 (got {self.rtol:g}): a relative tolerance of 1 or more asks "
                                     "for no correct digit"))
        if self.atol < MIN_ATOL:
            problems.append(("atol", f"must be >= {MIN_ATOL:g} (got {self.atol:g}): far below the roundoff of a "
                                     "state of order 1 the integrator's step size collapses"))
        samples = self.t_final * self.sample_rate + 1.0
        if samples > self.max_samples:
            problems.append(("", f"t_final × sample_rate = {self.t_final:g} s × {self.sample_rate:g} Hz asks for "
                                 f"{samples:.4g} output samples, more than max_samples = {self.max_samples}; "
                                 "lower t_final or sample_rate, or raise simulation.max_samples "
                                 f"(at most {MAX_SAMPLES_LIMIT}, about 1.1 kB of memory each)"))
        if problems:
            raise FieldProblems(problems)
        return self


class ScanSpec(_Spec):
    """Amplitudes scanned [rad]: ``steps`` values from ``min`` to ``max``."""

    min: Amplitude = 0.01
    max: Amplitude = 1.0
    steps: Annotated[int, BeforeValidator(not_bool), Field(ge=2)] = 100

    @model_validator(mode="after")
    def _ordered(self) -> ScanSpec:
        if self.min >= self.max:
            raise FieldProblems([("max", f"must be > min (got {self.max:g} <= {self.min:g})")])
        return self


def _default_amplitudes() -> list[float]:
    return [0.15, 0.35]


class AnalysisSpec(_Spec):
    """Orbit / ground-force analysis (Figure 4); ``kind: orbit_forces`` only."""

    amplitudes: Annotated[list[Amplitude], Field(min_length=1)] = Field(
        default_factory=_default_amplitudes
    )
    scan: ScanSpec = Field(default_factory=ScanSpec)


class ReturnMapSpec(_Spec):
    """Poincaré return-map analysis of a gait (``kind: gait`` only; section: each landing).

    Newton's method from the gait's last landing to ``tol``, its starting Jacobian ``zero``
    (a fixed-point iteration, enough for a contracting map) or ``finite_difference`` (step
    ``newton_step``); the Jacobian's eigenvalues at the two ``fd_steps`` (central or forward
    differences); ``perturbed_starts`` starts at distance ``perturbation`` (max norm) from the
    fixed point, each iterated ``perturbed_hops`` times; ``cycle_time`` [s] bounds one cycle.
    """

    enabled: Flag = True
    tol: Annotated[Positive, Field(ge=1e-12, le=1.0)] = 1.0e-6  # [rad, m/s, rad/s]: P itself is computed to ~1e-7
    initial_jacobian: Literal["zero", "finite_difference"] = "zero"
    newton_step: Annotated[Positive, Field(le=0.1)] = 1.0e-3
    max_iterations: Annotated[Count, Field(le=200)] = 30
    fd_steps: Annotated[list[Annotated[Positive, Field(le=0.1)]], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [1.0e-4, 3.0e-5])
    central: Flag = False
    perturbed_starts: Annotated[int, BeforeValidator(not_bool), Field(ge=0, le=10)] = 2
    perturbation: Annotated[Positive, Field(le=1.0)] = 1.0e-3
    perturbed_hops: Annotated[Count, Field(le=50)] = 3
    cycle_time: Annotated[Positive, Field(le=1e3)] = 6.0

    @model_validator(mode="after")
    def _distinct_steps(self) -> ReturnMapSpec:
        if self.fd_steps[0] == self.fd_steps[1]:
            raise FieldProblems([("fd_steps", "the two steps must differ (their agreement shows convergence)")])
        return self


class GaitSearchSpec(_Spec):
    """Where to look for a gait (``kind: gait`` only): the spec's gait run once for every orbit
    amplitude [rad] and rejoin phase (``nearest`` or [rad]) of these lists, without outputs."""

    amplitudes: Annotated[list[Amplitude], Field(min_length=1, max_length=50)]
    rejoin: Annotated[list[Annotated[Union[Literal["nearest"], float], BeforeValidator(_rejoin)]],
                      Field(min_length=1, max_length=200)]

    @model_validator(mode="after")
    def _bounded(self) -> GaitSearchSpec:
        if len(self.amplitudes) * len(self.rejoin) > 1000:
            raise FieldProblems([("", f"{len(self.amplitudes)} amplitudes × {len(self.rejoin)} phases is more than "
                                      "1000 runs")])
        return self


SWEEP_FORBIDDEN_ROOTS = ("name", "description", "kind", "sweep")


class SweepSpec(_Spec):
    """One spec parameter (dotted key path) run at each of ``values``."""

    parameter: Annotated[str, Field(min_length=1)]
    values: Annotated[list[Any], Field(min_length=1)]


class OutputsSpec(_Spec):
    """Which artefacts to write; ``frame_spacing`` [s] between drawn robot frames.

    ``points`` (sweeps): ``metrics`` writes only each point's spec.yaml and summary.json;
    ``full`` also its dataset, recording and report as the flags above say. One point's
    outputs can be had later with ``twolink run SPEC --point N``.
    """

    recording: Flag = True
    dataset: Flag = True
    report: Flag = True
    frame_spacing: Positive = 0.08
    points: Literal["metrics", "full"] = "metrics"


# --------------------------------------------------------------------------- expectations


class Expectation(_Spec):
    """A check on one summary metric: ``equals``, ``approx`` + ``tol``, or ``min``/``max``.

    Evaluated against a run's result by `twolink.experiment.expectations`.
    """

    metric: Annotated[str, Field(min_length=1)]
    equals: Any = None
    approx: Real | None = None
    tol: Positive | None = None
    min: Real | None = None
    max: Real | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Expectation:
        forms = []
        if self.equals is not None:
            forms.append("equals")
        if self.approx is not None or self.tol is not None:
            forms.append("approx")
        if self.min is not None or self.max is not None:
            forms.append("min/max")
        problems: list[tuple[str, str]] = []
        if not forms:
            problems.append(("", "needs one of equals, approx + tol, or min/max"))
        elif len(forms) > 1:
            problems.append(("", f"use only one of equals, approx + tol, min/max (got {', '.join(forms)})"))
        if self.equals is not None and not isinstance(self.equals, (str, int, float, bool)):
            problems.append(("equals", f"must be a string, number or boolean (got {type(self.equals).__name__})"))
        if (self.approx is None) != (self.tol is None):
            key = "tol" if self.tol is None else "approx"
            problems.append((key, "approx and tol must be given together"))
        if self.min is not None and self.max is not None and self.min > self.max:
            problems.append(("max", f"must be >= min (got {self.max:g} < {self.min:g})"))
        if problems:
            raise FieldProblems(problems)
        return self

    def check(self, value: Any) -> str | None:
        """Check a metric value: ``None`` if the expectation holds, else a message naming the
        metric, the value and the bound (`twolink.experiment.expectations.check_value`)."""
        return check_value(self, value)


# --------------------------------------------------------------------------- experiment


def _field_walk(spec: BaseModel, parts: list[str]) -> str | None:
    """Follow ``parts`` through the spec's fields; return a problem message or None."""
    node: Any = spec
    for depth, part in enumerate(parts):
        where = ".".join(parts[: depth + 1])
        if isinstance(node, BaseModel):
            fields = type(node).model_fields
            if part not in fields:
                return f"{where!r} is not a spec key (valid here: {', '.join(fields)})"
            node = getattr(node, part)
        elif isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                return f"{where!r}: index out of range for a list of {len(node)}"
            node = node[int(part)]
        elif node is None:
            return f"{'.'.join(parts[:depth])!r} is not set in this spec"
        else:
            return f"{'.'.join(parts[:depth])!r} has no sub-keys"
    return None


#: Longest ``name`` [characters; the name is ASCII, so bytes too]. It names the run directory, which
#: gets longer on disk: ``+<8 hex>`` for a run with overrides, ``-point-<N>`` / ``-point<N>`` for one
#: point of a sweep or map, ``.tmp-XXXXXXXX`` / ``.old-XXXXXXXX`` while it is staged or replaced; 128
#: leaves room for all of them within a file name's 255 bytes (NAME_MAX).
MAX_NAME_LENGTH = 128


def _registered_kind(value: Any) -> Any:
    """``kind:`` must name a kind of `registry.KINDS` (the same error as a ``Literal`` field)."""
    names = registry.kind_names()
    if not isinstance(value, str) or value not in names:
        quoted = [repr(n) for n in names]
        expected = quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"
        raise PydanticCustomError("literal_error", "Input should be {expected}", {"expected": expected})
    return value


class ExperimentSpec(_Spec):
    """A complete experiment: robot, initial state, controller, integration, outputs."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]+$", max_length=MAX_NAME_LENGTH)]
    description: str = ""
    kind: Annotated[str, BeforeValidator(_registered_kind)] = "simulate"
    robot: RobotSpec = Field(default_factory=RobotSpec)
    initial: InitialSpec
    controller: ControllerSpec
    simulation: SimulationSpec = Field(default_factory=SimulationSpec)
    analysis: AnalysisSpec | None = None
    sweep: SweepSpec | None = None
    return_map: ReturnMapSpec | None = None
    gait_search: GaitSearchSpec | None = None
    grid: dict[str, Any] | None = None
    outputs: OutputsSpec = Field(default_factory=OutputsSpec)
    expect: list[Expectation] = Field(default_factory=list)

    @property
    def has_phi(self) -> bool:
        """True if the controller defines the constraint angle ``phi``."""
        return isinstance(self.controller, RegulatorControllerSpec)

    @model_validator(mode="after")
    def _consistent(self) -> ExperimentSpec:
        problems: list[tuple[str, str]] = []
        ctype = self.controller.type
        for flag in ("equilibrium", "on_orbit"):
            if getattr(self.initial, flag) and not self.has_phi:
                problems.append(
                    (f"initial.{flag}",
                     f"needs a controller with phi (regulator or hop), not {ctype!r}")
                )
        if not self.initial.preset:
            from ..model.kinematics import heights  # compiled kernels: not for 'twolink --help'

            foot, joint, tip = heights(self.robot.to_parameters(), self.initial.state())
            for label, h in (("joint (m2)", joint), ("tip (m3)", tip)):
                if h < -1e-12:
                    problems.append(
                        ("initial", f"{label} starts below the ground (height {float(h):.4g} m)")
                    )
        if self.kind == "orbit_forces":
            if self.analysis is None:
                problems.append(("analysis", "required for kind: orbit_forces"))
            if not self.has_phi:
                problems.append(
                    ("controller.type",
                     f"kind: orbit_forces needs a regulator or hop controller, not {ctype!r}")
                )
        elif self.analysis is not None and self.kind != "map":  # a map of orbit_forces points has one
            problems.append(("analysis", "only used with kind: orbit_forces (or a map of its points)"))
        if self.kind == "sweep":
            if self.sweep is None:
                problems.append(("sweep", "required for kind: sweep"))
            else:
                parts = self.sweep.parameter.split(".")
                if parts[0] in SWEEP_FORBIDDEN_ROOTS:
                    problems.append(("sweep.parameter", f"cannot sweep {parts[0]!r}"))
                elif any(not p for p in parts):
                    problems.append(("sweep.parameter", f"malformed key path {self.sweep.parameter!r}"))
                else:
                    message = _field_walk(self, parts)
                    if message:
                        problems.append(("sweep.parameter", message))
        elif self.sweep is not None:
            problems.append(("sweep", "only used with kind: sweep"))
        if self.kind == "gait":
            if ctype != "hop":
                problems.append(("controller.type", f"kind: gait needs a hop controller, not {ctype!r}"))
            elif self.controller.gait is None:
                problems.append(("controller.gait", "required for kind: gait"))
        else:
            problems += [(key, "only used with kind: gait") for key in ("return_map", "gait_search")
                         if getattr(self, key) is not None]
        if self.kind == "map":  # the grid itself is checked by the map kind (kinds/map.py)
            if self.grid is None:
                problems.append(("grid", "required for kind: map"))
        elif self.grid is not None:
            problems.append(("grid", "only used with kind: map"))
        if problems:
            raise FieldProblems(problems)
        return self

    def resolved_dict(self) -> dict[str, Any]:
        """All fields with defaults filled, as plain JSON/YAML-safe data (angles as floats)."""
        return self.model_dump(mode="json")

    def spec_hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of `resolved_dict`, less the keys of `HASH_NEUTRAL_DEFAULTS`
        that hold their default."""
        resolved = self.resolved_dict()
        for path, default in HASH_NEUTRAL_DEFAULTS.items():
            *parents, last = path.split(".")
            node: Any = resolved
            for key in parents:
                node = node.get(key) if isinstance(node, dict) else None
            if isinstance(node, dict) and last in node and node[last] == default:
                del node[last]
        canonical = json.dumps(
            resolved, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
            allow_nan=False,
        )
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()
