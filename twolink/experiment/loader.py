"""Loading experiment specs: YAML or a mapping, with command-line overrides, to a validated `ExperimentSpec`.

Every problem a user can make in a spec file (missing file, YAML syntax, wrong type,
unknown key, physically invalid value, ...) is reported as a `Problem` with the file,
the dotted key path and a one-line message, collected in a `SpecError`. This module ties
together the bounded YAML reader (`twolink.experiment.yaml_reader`), the overrides
(`twolink.experiment.overrides`), pydantic's errors as problems (`twolink.experiment.problems`)
and the kind's own checks; their public names are importable from here too.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from os import PathLike
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..outputs.yaml_text import dump_yaml
from . import registry
from .overrides import (
    OVERRIDE_FILE,
    OverrideError,
    apply_override,
    apply_overrides,
    from_override,
    ignored_overrides,
    normalize_overrides,
    parse_override,
    yaml_scalar,
)
from .problems import Problem, SpecError, close_match, pydantic_problems
from .spec import ExperimentSpec
from .yaml_reader import ReadError, check_data_shape, read_spec_mapping, read_spec_text

__all__ = [
    "OVERRIDE_FILE",
    "OverrideError",
    "Problem",
    "SpecError",
    "apply_override",
    "close_match",
    "dump_resolved_yaml",
    "expand_specs",
    "load_spec",
    "normalize_overrides",
    "parse_override",
    "read_spec_mapping",
    "read_spec_text",
    "validate_mapping",
    "yaml_scalar",
]


def validate_mapping(
    data: Mapping[str, Any],
    file: str = "<spec>",
    overrides: str | Iterable[str] | None = (),
) -> ExperimentSpec:
    """Apply overrides to a raw spec mapping and validate it.

    Parameters
    ----------
    data : Mapping
        The spec as read from YAML (not modified).
    file : str
        Name used in problems.
    overrides : str or sequence of str
        ``dotted.key=value`` strings, applied in order before validation (`normalize_overrides`).
        An override of a key the spec varies point by point (a sweep's ``sweep.parameter``, a
        map's grid keys: the kind's ``varied_keys``) is a problem: every point would set it again.

    Raises
    ------
    SpecError
        With every problem found.
    TypeError
        ``overrides`` are not strings (`normalize_overrides`).
    """
    overrides = normalize_overrides(overrides)
    try:
        check_data_shape(data)
    except ReadError as exc:
        raise SpecError([Problem(file, exc.key_path, exc.message)]) from None
    merged, applied = apply_overrides(data, overrides)
    if applied:
        try:  # an override's key path and value are each bounded, but not their sum
            check_data_shape(merged)
        except ReadError as exc:
            raise SpecError([from_override(Problem(file, exc.key_path, exc.message), applied)]) from None
    try:
        spec = ExperimentSpec.model_validate(merged)
    except ValidationError as exc:
        raise SpecError([from_override(p, applied) for p in pydantic_problems(exc, file)]) from None
    except ArithmeticError as exc:  # the bounds on each value are meant to make this unreachable
        raise SpecError([Problem(file, "", f"values too extreme to compute with ({type(exc).__name__}: {exc})")]) from None
    kind = registry.get_kind(spec.kind)
    kind.check_spec(spec, file)
    varied_keys = getattr(kind, "varied_keys", None)
    if applied and varied_keys is not None:
        ignored = ignored_overrides(applied, varied_keys(spec, file), file)
        if ignored:
            raise SpecError(ignored)
    return spec


def load_spec(path: str | PathLike[str], overrides: str | Iterable[str] | None = ()) -> ExperimentSpec:
    """Load, override and validate a YAML experiment spec.

    Parameters
    ----------
    path : str or PathLike
        The spec file.
    overrides : str or sequence of str
        ``dotted.key=value`` strings (a str is one); values are parsed as YAML and validated
        exactly like the file's own values.

    Returns
    -------
    ExperimentSpec

    Raises
    ------
    SpecError
        With every problem found (one `Problem` each).
    TypeError
        ``overrides`` are not strings (`normalize_overrides`).
    """
    overrides = normalize_overrides(overrides)  # before reading: a TypeError whatever the file
    return validate_mapping(read_spec_mapping(path), str(path), overrides)


# --------------------------------------------------------------------------- dumping


def dump_resolved_yaml(spec: ExperimentSpec) -> str:
    """The resolved spec (all defaults filled, angles as floats) as YAML text.

    The text loads back (`load_spec`) to an equal spec with the same `spec_hash`.
    """
    return f"# resolved twolink spec; spec_hash: {spec.spec_hash()}\n{dump_yaml(spec.resolved_dict())}"


def expand_specs(paths: Iterable[str | PathLike[str]]) -> list[Path]:
    """Spec files of ``paths``: a directory gives its ``*.yaml`` (sorted), a file itself.

    Duplicates (same resolved path) are dropped; a missing path is kept so that loading it
    reports the problem.
    """
    out: list[Path] = []
    seen: set[Path] = set()
    for raw in paths:
        path = Path(raw)
        items = sorted(path.glob("*.yaml")) if path.is_dir() else [path]
        for item in items:
            key = item.resolve()
            if key not in seen:
                seen.add(key)
                out.append(item)
    return out
