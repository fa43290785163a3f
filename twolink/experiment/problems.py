"""One-line problems of a spec: `Problem`, `SpecError`, and pydantic's validation errors translated into them.

A `Problem` is the file, the dotted key path and a one-line message (``hop.yaml: robot.m1: must be >
0 (got -1)``); `pydantic_problems` turns a ``ValidationError`` of `ExperimentSpec` into them: key paths
without pydantic's union tags, each `FieldProblems` entry at its own key, unknown keys with the
close match or the controller type they belong to, and the messages of the bounds in words.
"""

from __future__ import annotations

import difflib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import NoneType, UnionType
from typing import Any

from pydantic import BaseModel, ValidationError

from .spec import CONTROLLER_TYPES, ExperimentSpec, FieldProblems

__all__ = ["Problem", "SpecError", "close_match", "describe", "pydantic_problems"]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a spec.

    Attributes
    ----------
    file : str
        The spec file as given by the user, or ``<override>``.
    key_path : str
        Dotted key path (``robot.m1``, ``controller.poles[2]``); ``""`` for the file itself.
    message : str
        What is wrong, in one line.
    """

    file: str
    key_path: str
    message: str

    def __str__(self) -> str:
        if self.key_path:
            return f"{self.file}: {self.key_path}: {self.message}"
        return f"{self.file}: {self.message}"


class SpecError(Exception):
    """A spec could not be loaded; ``problems`` lists every problem found."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        self.problems: list[Problem] = list(problems)
        super().__init__(str(self))

    def __str__(self) -> str:
        return "\n".join(str(p) for p in self.problems)


def describe(value: Any) -> str:
    """A value as a problem shows it: ``a mapping``, ``a list``, ``null``, ``true``, a quoted string
    (shortened past 60 characters), a float with ``%g``."""
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return repr(value) if len(value) <= 60 else repr(value[:57] + "...")
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _unwrap(annotation: Any) -> Any:
    """Strip ``Annotated`` and ``Optional``; a union of models is returned as a tuple."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin is typing.Union or origin is UnionType:
            args = [a for a in typing.get_args(annotation) if a is not NoneType]
            if len(args) == 1:
                annotation = args[0]
            else:
                return tuple(args)
        else:
            return annotation


def _is_model(t: Any) -> bool:
    return isinstance(t, type) and issubclass(t, BaseModel)


def _clean_loc(loc: tuple[Any, ...]) -> tuple[list[str | int], type[BaseModel] | None]:
    """Drop discriminated-union tags from a pydantic ``loc``.

    Returns the key path and the model in which the last key was looked up.
    """
    parts: list[str | int] = []
    current: Any = ExperimentSpec
    parent: type[BaseModel] | None = None
    for elem in loc:
        t = _unwrap(current) if current is not None else None
        if isinstance(t, tuple) and all(_is_model(a) for a in t) and isinstance(elem, str):
            tagged = {typing.get_args(a.model_fields["type"].annotation)[0]: a
                      for a in t if "type" in a.model_fields}
            if elem in tagged:
                current = tagged[elem]
                continue
        if _is_model(t):
            parent = t
            parts.append(elem)
            field = t.model_fields.get(elem) if isinstance(elem, str) else None
            current = field.annotation if field is not None else None
        elif typing.get_origin(t) is list and isinstance(elem, int):
            parts.append(elem)
            current = typing.get_args(t)[0]
        else:
            parts.append(elem)
            current = None
    return parts, parent


def _join(parts: Sequence[str | int]) -> str:
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _unknown_key(key: Any, model: type[BaseModel] | None) -> str:
    if model is None:
        return "unknown key"
    valid = list(model.model_fields)
    if "type" in valid and model in CONTROLLER_TYPES.values():
        ctype = typing.get_args(model.model_fields["type"].annotation)[0]
        owners = [t for t, cls in CONTROLLER_TYPES.items() if key in cls.model_fields]
        if owners:
            return (f"unknown key for controller type {ctype!r}; "
                    f"it belongs to type {' or '.join(repr(o) for o in owners)}")
    match = close_match(str(key), valid)
    if match:
        return f"unknown key; did you mean {match!r}?"
    return f"unknown key; valid keys: {', '.join(valid)}"


def close_match(word: str, candidates: Sequence[str]) -> str | None:
    """The candidate ``word`` is most likely a misspelling of, or ``None`` if none is close.

    Close: a difflib similarity ratio of at least 0.6 (``simulaton``/``simulation``,
    ``rtoll``/``rtol``), or 0.5 with the same first letter (``mass1``/``m1``). ``foo`` and
    ``robot`` share two letters out of order (ratio 0.5): not a suggestion.
    """
    match = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
    if not match:
        same_start = [c for c in candidates if c[:1].lower() == word[:1].lower()]
        match = difflib.get_close_matches(word, same_start, n=1, cutoff=0.5)
    return match[0] if match else None


def _num(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _message(err: Mapping[str, Any], model: type[BaseModel] | None) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    got = f"(got {describe(err.get('input'))})"
    if kind == "missing":
        return "required key missing"
    if kind == "extra_forbidden":
        return _unknown_key(err["loc"][-1], model)
    bounds = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"),
              "less_than": ("<", "lt"), "less_than_equal": ("<=", "le")}
    if kind in bounds:
        op, name = bounds[kind]
        return f"must be {op} {_num(ctx.get(name))} {got}"
    if kind in ("float_parsing", "float_type"):
        return f"must be a number {got}"
    if kind == "finite_number":
        return f"must be a finite number {got}"
    if kind in ("int_parsing", "int_type", "int_from_float"):
        return f"must be an integer {got}"
    if kind in ("bool_type", "bool_parsing"):
        return f"must be true or false {got}"
    if kind == "string_type":
        return f"must be a string {got}"
    if kind == "string_too_short":
        return "must not be empty"
    if kind == "string_too_long":
        return f"must be at most {ctx.get('max_length')} characters (got {len(str(err.get('input')))})"
    if kind == "string_pattern_mismatch":
        if ctx.get("pattern") == r"^[A-Za-z0-9_-]+$":
            return f"must contain only letters, digits, '_' and '-' {got}"
        return f"must match {ctx.get('pattern')} {got}"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')} {got}"
    if kind == "union_tag_invalid":
        return f"must be one of {ctx.get('expected_tags')} (got {ctx.get('tag')!r})"
    if kind == "union_tag_not_found":
        return f"required key missing (one of {', '.join(repr(t) for t in CONTROLLER_TYPES)})"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"must be a mapping {got}"
    if kind in ("list_type", "tuple_type"):
        return f"must be a list {got}"
    if kind == "too_short":
        return f"must have at least {ctx.get('min_length')} item(s) (got {ctx.get('actual_length')})"
    if kind == "too_long":
        return f"must have at most {ctx.get('max_length')} item(s) (got {ctx.get('actual_length')})"
    if kind == "invalid_key":
        return f"keys must be strings {got}"
    if kind in ("value_error", "assertion_error"):
        error = ctx.get("error")
        return str(error) if error is not None else err["msg"]
    return err["msg"]


def pydantic_problems(exc: ValidationError, file: str) -> list[Problem]:
    """The `Problem`\\ s of a ``ValidationError`` of `ExperimentSpec` (one per error; one per entry of a
    `FieldProblems`, at its own key path), each named ``file``."""
    problems: list[Problem] = []
    for err in exc.errors():
        parts, model = _clean_loc(tuple(err["loc"]))
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            parts = [*parts, "type"]
        error = (err.get("ctx") or {}).get("error")
        if err["type"] == "value_error" and isinstance(error, FieldProblems):
            for rel, message in error.problems:
                problems.append(Problem(file, _join([*parts, *(rel.split(".") if rel else [])]), message))
        else:
            problems.append(Problem(file, _join(parts), _message(err, model)))
    return problems
