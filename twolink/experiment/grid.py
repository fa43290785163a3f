"""Grids over several spec keys: the points of a gait map (``kind: map``).

A map spec is an ordinary spec of the point's kind plus ``kind: map`` and a ``grid:``
section that names two or more dotted spec keys, each with its values::

    kind: map
    grid:
      controller.orbit.amplitude: {start: 0.40, stop: 0.62, num: 23}   # num values, ends included
      controller.orbit.phase: {start: 2.3, stop: 3.1, step: 0.1}       # start, start + step, ... <= stop
      controller.poles: {values: [[-5, -5, -5, -5], [-4, -4, -4, -4]]} # explicit values (or a plain list)
      point_kind: simulate       # the kind of every point: simulate (default) or orbit_forces
      max_points: 5000           # refuse larger grids (default and ceiling: MAX_POINTS)

The points are the Cartesian product of the axes, the first key varying slowest. Each is
the resolved base spec with the keys set as by a command-line override (`apply_override`),
validated like a file. Range values are rounded to `RANGE_DIGITS` significant digits so
that a finer grid has exactly the values of a coarser one where they coincide (and
reuses their cached results). Range bounds and steps accept expressions in ``pi``.

A point whose value makes an invalid spec is not an error of the map: it is a point with
outcome ``invalid`` (reason: the key at fault). The map spec itself is checked like any
spec: problems are `Problem`\\ s with file, key path (``grid.<key>.num``) and message. Each
key is given once (dotted or nested, not both), and explicit values are finite and distinct:
rows, cache and figures key a point by its values.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from .loader import load_spec, validate_mapping
from .overrides import apply_override, yaml_scalar
from .problems import Problem, SpecError, describe
from .spec import MAX_NAME_LENGTH, Expectation, ExperimentSpec, _field_walk, parse_angle

__all__ = [
    "MAX_POINTS",
    "RANGE_DIGITS",
    "POINT_KINDS",
    "GridAxis",
    "GridPoint",
    "MapSpec",
    "axis_values",
    "expand_grid",
    "key_unit",
    "load_map_spec",
    "map_of",
    "map_spec_from_base",
    "point_name",
    "reproduce_command",
    "varied_keys",
    "yaml_scalar",
]

#: Most points a map may have (the default and the ceiling of ``grid.max_points``). At about
#: 15 ms per hop (compiled simulator) this is 5 minutes on one core; a bigger study is several maps.
MAX_POINTS = 20_000
#: Significant digits of values generated from a range.
RANGE_DIGITS = 12
#: Kinds a map's points can be.
POINT_KINDS = ("simulate", "orbit_forces")
#: Grid keys that are not spec keys.
_RESERVED = ("point_kind", "max_points")
#: Spec roots a grid may not vary (they do not describe the experiment, or are the map itself).
_FORBIDDEN_ROOTS = ("name", "description", "kind", "sweep", "grid", "expect", "outputs")

#: Units of spec keys by their last part (for axis labels and the parquet metadata).
_KEY_UNITS = {
    "m1": "kg", "m2": "kg", "m3": "kg", "l1": "m", "l2": "m", "g": "m/s^2", "mu_s": "", "mu_d": "",
    "amplitude": "rad", "phase": "rad", "phi": "rad", "poles": "1/s", "torque_limit": "N m",
    "torque": "N m", "recovery_time": "s", "excitation_time": "s", "min_clearance": "m", "alpha1": "1/s", "alpha2": "1/s^2",
    "t_final": "s", "max_step": "s", "sample_rate": "Hz", "x": "m", "y": "m", "theta1": "rad",
    "theta2": "rad", "dx": "m/s", "dy": "m/s", "dtheta1": "rad/s", "dtheta2": "rad/s",
}


def key_unit(key: str) -> str:
    """SI unit of a dotted spec key (``""`` when dimensionless or unknown)."""
    return _KEY_UNITS.get(key.rsplit(".", 1)[-1], "")


# --------------------------------------------------------------------------- axes


def _not_bool(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError(f"must be a number, not a boolean ({str(value).lower()})")
    return value


_Bound = Annotated[float, BeforeValidator(parse_angle)]


class GridAxis(BaseModel):
    """One axis of a grid: explicit ``values``, or ``start``/``stop`` with ``num`` or ``step``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    values: Annotated[list[Any], Field(min_length=1)] | None = None
    start: _Bound | None = None
    stop: _Bound | None = None
    num: Annotated[int, BeforeValidator(_not_bool), Field(ge=1)] | None = None
    step: Annotated[_Bound, Field(gt=0)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> GridAxis:
        ranged = [k for k in ("start", "stop", "num", "step") if getattr(self, k) is not None]
        if self.values is not None:
            if ranged:
                raise ValueError(f"give either values or a range, not both (got values and {', '.join(ranged)})")
            return self
        if self.start is None or self.stop is None:
            raise ValueError("needs values, or start and stop with num or step")
        if (self.num is None) == (self.step is None):
            raise ValueError("a range needs exactly one of num and step")
        if self.step is not None and self.stop < self.start:
            raise ValueError(f"stop must be >= start with a step (got start {self.start:g}, stop {self.stop:g})")
        return self

    def count(self) -> int:
        """Number of values, computed without generating them."""
        if self.values is not None:
            return len(self.values)
        if self.num is not None:
            return self.num
        span = (self.stop - self.start) / self.step
        return int(math.floor(span * (1 + 1e-12) + 1e-9)) + 1 if math.isfinite(span) else MAX_POINTS + 1


def _rounded(x: float) -> float:
    return float(f"{x:.{RANGE_DIGITS}g}") + 0.0  # + 0.0 turns -0.0 into 0.0


def axis_values(axis: GridAxis) -> list[Any]:
    """The values of one axis (ranges rounded to `RANGE_DIGITS` significant digits)."""
    if axis.values is not None:
        return list(axis.values)
    n = axis.count()
    if axis.num is not None:
        if n == 1:
            return [_rounded(axis.start)]
        return [_rounded(axis.start + (axis.stop - axis.start) * k / (n - 1)) for k in range(n)]
    return [_rounded(axis.start + k * axis.step) for k in range(n)]


# --------------------------------------------------------------------------- the map spec


@dataclass(frozen=True)
class MapSpec:
    """A validated map spec.

    Attributes
    ----------
    name, description : str
    file : str
        The spec file as given (for problems and the reproduce commands).
    base : ExperimentSpec
        The spec of the point's kind that every point starts from (no expectations).
    axes : list of (str, list)
        Each grid key with its values, in the spec's order.
    point_kind : str
        ``simulate`` or ``orbit_forces``.
    max_points : int
    expect : list of Expectation
        Checks on the map's own summary (``outcome_counts.hopped``, ``hop_extent.0.min`` ...).
    mapping : dict
        The map spec as resolved (base resolved, ``kind: map``, the grid, the expectations).
    """

    name: str
    description: str
    file: str
    base: ExperimentSpec
    axes: list[tuple[str, list[Any]]]
    point_kind: str
    max_points: int
    expect: list[Expectation] = field(default_factory=list)
    mapping: dict[str, Any] = field(default_factory=dict)

    @property
    def keys(self) -> list[str]:
        """The grid keys."""
        return [k for k, _ in self.axes]

    @property
    def n_points(self) -> int:
        """Number of points of the grid."""
        return math.prod(len(v) for _, v in self.axes)

    @property
    def outputs(self):
        """The base spec's ``outputs`` (``report`` decides whether figures and report.md are written)."""
        return self.base.outputs


def _pydantic_problems(exc: ValidationError, file: str, prefix: str) -> list[Problem]:
    out = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key; valid keys: values, start, stop, num, step"
        elif err["type"] == "missing":
            msg = "required key missing"
        out.append(Problem(file, f"{prefix}.{loc}" if loc else prefix, msg))
    return out


_AXIS_FIELDS = frozenset(GridAxis.model_fields)


def _spelling(path: Sequence[str]) -> str:
    """How a grid key was written: ``robot.m1: ...``, or nested ``robot: {m1: ...}``."""
    text = f"{path[-1]}: ..."
    for part in reversed(path[:-1]):
        text = f"{part}: {{{text}}}"
    return text


def _flatten(raw: Mapping[str, Any], file: str) -> tuple[dict[str, Any], list[Problem]]:
    """Grid entries by dotted key (parts stripped of blanks), and the keys written twice.

    A key may be written dotted (``robot.m1:``), nested (``robot: {m1: ...}``, what an
    override ``grid.robot.m1=[...]`` makes when the file has no such key) or half and half;
    one written two ways is a problem naming both spellings, not one of them dropped.
    """
    out: dict[str, Any] = {}
    spelled: dict[str, list[str]] = {}
    problems: list[Problem] = []

    def walk(prefix: str, path: list[str], node: Mapping[str, Any]) -> None:
        for k, v in node.items():
            if not prefix and k in _RESERVED:
                out[k] = v
                continue
            key = ".".join(p.strip() for p in (f"{prefix}.{k}" if prefix else str(k)).split("."))
            if isinstance(v, Mapping) and v and not set(v) & _AXIS_FIELDS:
                walk(key, [*path, str(k)], v)
            elif key in out:
                problems.append(Problem(file, f"grid.{key}", f"given twice, as {_spelling(spelled[key])!r} and as "
                                                             f"{_spelling([*path, str(k)])!r}; write it once"))
            else:
                out[key], spelled[key] = v, [*path, str(k)]

    walk("", [], raw)
    return out, problems


def _non_finite(value: Any) -> float | None:
    """The first NaN or infinity in ``value`` (a number, or lists and mappings of them), else None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else value
    children = value.values() if isinstance(value, Mapping) else value if isinstance(value, list) else ()
    for child in children:
        bad = _non_finite(child)
        if bad is not None:
            return bad
    return None


def _hashable(value: Any) -> Any:
    """``value`` as a dict key: equal for values a map cannot tell apart (``1`` and ``1.0``, as the rows' keys)."""
    if isinstance(value, list):
        return tuple(_hashable(v) for v in value)
    if isinstance(value, Mapping):
        return frozenset((k, _hashable(v)) for k, v in value.items())
    return value


def _value_problems(axis: GridAxis, values: list[Any], written: Any, file: str, where: str) -> list[Problem]:
    """NaN, infinities and repeated values of an axis: the rows, the cache and the figures key
    points by their values, and NaN equals nothing (a map ran, then failed on ``KeyError: nan``)."""
    if axis.values is None:
        seen: set[Any] = set()
        for v in values:
            if v in seen:
                return [Problem(file, where, f"gives the value {v:g} more than once, once rounded to {RANGE_DIGITS} "
                                             "significant digits; use fewer values (num) or a larger step")]
            seen.add(v)
        return []
    problems: list[Problem] = []
    first: dict[Any, int] = {}
    at = (lambda i: f"{where}[{i}]") if isinstance(written, list) else (lambda i: f"{where}.values[{i}]")
    for i, v in enumerate(values):
        bad = _non_finite(v)
        if bad is not None:
            what = f"must be a finite number (got {bad})" if bad is v else f"must hold only finite numbers (holds {bad})"
            problems.append(Problem(file, at(i), what))
            continue
        try:
            j = first.setdefault(_hashable(v), i)
        except TypeError:  # unhashable: not a YAML value
            continue
        if j != i:
            problems.append(Problem(file, at(i), f"repeats {at(j)} ({describe(v)}); give each value once"))
    return problems


def _parse_grid(raw: Any, base: ExperimentSpec, file: str) -> tuple[list[tuple[str, list[Any]]], str, int, list[Problem]]:
    problems: list[Problem] = []
    if not isinstance(raw, Mapping):
        return [], "simulate", MAX_POINTS, [Problem(file, "grid", "must be a mapping of dotted spec keys to their values")]
    point_kind = raw.get("point_kind", "simulate")
    if point_kind not in POINT_KINDS:
        problems.append(Problem(file, "grid.point_kind", f"must be one of {', '.join(POINT_KINDS)} (got {point_kind!r})"))
        point_kind = "simulate"
    max_points = raw.get("max_points", MAX_POINTS)
    if isinstance(max_points, bool) or not isinstance(max_points, int) or not 1 <= max_points <= MAX_POINTS:
        problems.append(Problem(file, "grid.max_points", f"must be an integer in [1, {MAX_POINTS}] (got {max_points!r})"))
        max_points = MAX_POINTS
    axes: list[tuple[str, list[Any]]] = []
    counts: list[int] = []
    entries, twice = _flatten(raw, file)
    problems += twice
    for key, spec in entries.items():
        if key in _RESERVED:
            continue
        where = f"grid.{key}"
        parts = [p.strip() for p in str(key).split(".")]
        if any(not p for p in parts):
            problems.append(Problem(file, where, "malformed key path (expected a dotted spec key)"))
            continue
        if parts[0] in _FORBIDDEN_ROOTS:
            problems.append(Problem(file, where, f"cannot vary {parts[0]!r} over a grid"))
            continue
        message = _field_walk(base, parts)
        if message:
            problems.append(Problem(file, where, message))
            continue
        clash = next((k for k, _ in axes if k == key or k.startswith(key + ".") or key.startswith(k + ".")), None)
        if clash is not None:
            problems.append(Problem(file, where, f"overlaps the grid key {clash!r}"))
            continue
        try:
            axis = GridAxis(values=list(spec)) if isinstance(spec, list) else GridAxis.model_validate(spec)
        except ValidationError as exc:
            problems += _pydantic_problems(exc, file, where)
            continue
        n = axis.count()
        if n > max_points:
            problems.append(Problem(file, where, f"has {n} values, more than max_points = {max_points}"))
            continue
        values = axis_values(axis)
        bad = _value_problems(axis, values, spec, file, where)
        if bad:
            problems += bad
            continue
        counts.append(n)
        axes.append((key, values))
    if not problems and len(axes) < 2:
        problems.append(Problem(file, "grid", f"needs at least two keys to vary (got {len(axes)}); "
                                              "use kind: sweep for one"))
    total = math.prod(counts) if counts else 0
    if not problems and total > max_points:
        sizes = " x ".join(str(c) for c in counts)
        problems.append(Problem(file, "grid", f"{sizes} = {total} points, more than max_points = {max_points} "
                                              f"(the ceiling is {MAX_POINTS}); use a coarser grid or several maps"))
    return axes, point_kind, max_points, problems


def map_of(spec: ExperimentSpec, file: str = "<spec>") -> MapSpec:
    """The `MapSpec` of a validated ``kind: map`` spec (raises `SpecError` naming ``file`` and the key).

    The base is the spec itself as a spec of the point's kind (``grid.point_kind``), without
    the grid and without the map's expectations (which are checked against the map).
    """
    raw_grid = spec.grid
    point_kind = raw_grid.get("point_kind", "simulate") if isinstance(raw_grid, Mapping) else "simulate"
    data = spec.resolved_dict()
    data.update(kind=point_kind if point_kind in POINT_KINDS else "simulate", grid=None, expect=[])
    base = validate_mapping(data, file)
    return map_spec_from_base(base, raw_grid, spec.expect, file)


def map_spec_from_base(
    base: ExperimentSpec, raw_grid: Any, expect: Sequence[Expectation], file: str,
    problems: Sequence[Problem] = (),
) -> MapSpec:
    """The map of ``raw_grid`` (the ``grid:`` mapping as written) over the point spec ``base``.

    ``base`` is the map spec as a spec of the point's kind; its own expectations are dropped
    (``expect`` are the map's). Raises `SpecError` with ``problems`` and the grid's problems.
    """
    base = base.model_copy(update={"expect": []})
    axes, point_kind, max_points, grid_problems = _parse_grid(raw_grid, base, file)
    problems = [*problems, *grid_problems]
    if not problems:
        last = point_name(base.name, math.prod(len(v) for _, v in axes) - 1)
        if len(last) > MAX_NAME_LENGTH:
            problems.append(Problem(file, "name", f"is too long for a map of this size: the run of its last point "
                                                  f"is named {last[:12]}...{last[-12:]} ({len(last)} characters, at "
                                                  f"most {MAX_NAME_LENGTH}); use a shorter name"))
    if problems:
        raise SpecError(problems)
    grid_out: dict[str, Any] = {k: {"values": v} for k, v in axes}
    grid_out.update(point_kind=point_kind, max_points=max_points)
    resolved = base.resolved_dict()
    resolved.update(kind="map", grid=grid_out, expect=[e.model_dump(mode="json", exclude_none=True) for e in expect])
    return MapSpec(base.name, base.description, file, base, axes, point_kind, max_points, list(expect), resolved)


def varied_keys(spec: ExperimentSpec, file: str = "<spec>") -> dict[str, str]:
    """The spec keys a map varies, each with the grid key that holds its values (``robot.m1`` ->
    ``grid.robot.m1``): an override of one of them would be ignored at every point."""
    return {k: f"grid.{k}" for k in map_of(spec, file).keys}


def load_map_spec(path: str, overrides: Sequence[str] = ()) -> MapSpec:
    """Load a map spec file (`load_spec`) and return its `MapSpec` (raises `SpecError`)."""
    return map_of(load_spec(path, overrides), str(path))


# --------------------------------------------------------------------------- points


@dataclass(frozen=True)
class GridPoint:
    """One point of a grid.

    ``spec`` is the point's resolved spec, or None when its values make an invalid spec; then
    ``reason`` is the key at fault and ``message`` says why.
    """

    index: int
    values: dict[str, Any]
    spec: ExperimentSpec | None
    reason: str | None = None
    message: str = ""


def expand_grid(m: MapSpec) -> list[GridPoint]:
    """Every point of the map, the first key varying slowest."""
    base = m.base.resolved_dict()
    base["expect"] = []
    points = []
    keys = m.keys
    for index, combo in enumerate(itertools.product(*(v for _, v in m.axes))):
        values = dict(zip(keys, combo))
        data = base
        for key, value in values.items():
            data = apply_override(data, key, value)
        try:
            spec = validate_mapping(data, m.file)
        except SpecError as err:
            first = err.problems[0]
            message = "; ".join(f"{p.key_path}: {p.message}" if p.key_path else p.message for p in err.problems)
            points.append(GridPoint(index, values, None, first.key_path or "spec", message))
        else:
            points.append(GridPoint(index, values, spec))
    return points


# --------------------------------------------------------------------------- reproducing a point


def _quote(text: str) -> str:
    safe = all(c.isalnum() or c in "._-+=/:,[]" for c in text)
    return text if safe else "'" + text.replace("'", "'\\''") + "'"


def point_name(map_name: str, index: int) -> str:
    """The name of point ``index`` of a map run alone (`reproduce_command`): ``<map>-point<index>``."""
    return f"{map_name}-point{index}"


def reproduce_command(m: MapSpec, point: GridPoint, overrides: Sequence[str] = ()) -> str:
    """The ``twolink run`` command that runs this point alone, with all its outputs.

    After the map's own command-line ``overrides`` (those of the grid left out), it overrides
    the map spec back to the point's kind (``kind``, ``grid=null``, no map expectations),
    names the run ``<map>-point<index>`` (so it does not replace the map's own output
    directory) and sets each grid key.
    """
    kept = [o for o in overrides if o.partition("=")[0].strip().split(".")[0] != "grid"]
    parts = ["twolink", "run", m.file, *kept, f"kind={m.point_kind}", "grid=null", "expect=[]",
             f"name={point_name(m.name, point.index)}"]
    parts += [f"{k}={yaml_scalar(v)}" for k, v in point.values.items()]
    return " ".join(_quote(p) for p in parts)
