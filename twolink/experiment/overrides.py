"""Command-line overrides: ``dotted.key=value`` strings read, normalized and applied to a spec mapping.

`parse_override` splits the text and reads the value with the spec reader's YAML (same bounds);
`apply_override` sets a key path in a copy of a mapping; `normalize_overrides` is the one reading
of every API's ``overrides``; `yaml_scalar` writes a value an override reads back. `apply_overrides`,
`from_override` and `ignored_overrides` are what the loader does with a spec's overrides: apply them
in order, note on a problem which override set the value, refuse an override the kind would undo
at every point.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import yaml

from .problems import Problem, SpecError, describe
from .yaml_reader import MAX_DEPTH, ReadError, load_yaml

__all__ = [
    "MAX_OVERRIDE_BYTES",
    "OVERRIDE_FILE",
    "OverrideError",
    "apply_override",
    "apply_overrides",
    "from_override",
    "ignored_overrides",
    "normalize_overrides",
    "parse_override",
    "yaml_scalar",
]

OVERRIDE_FILE = "<override>"
"""`Problem.file` of problems in a command-line override itself."""

#: Largest override value read [bytes].
MAX_OVERRIDE_BYTES = 64 << 10


class OverrideError(ValueError):
    """An override key path cannot be applied to the mapping."""


def _clip(text: str, limit: int = 80) -> str:
    """``repr`` of ``text``, shortened to about ``limit`` characters (one readable line)."""
    return repr(text) if len(text) <= limit else repr(text[: limit - 3] + "...")


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``dotted.key=value`` and parse the value as YAML.

    Parameters
    ----------
    text : str
        The override as typed, e.g. ``controller.poles=[-4,-4,-4,-4]``.

    Returns
    -------
    (str, Any)
        The dotted key and the value (``yaml.safe_load`` of the text after ``=``).

    Raises
    ------
    OverrideError
        If there is no ``=``, the key is empty, has an empty part or more than `MAX_DEPTH`
        parts, or the value is not valid YAML or is beyond the reader's bounds (longer than
        `MAX_OVERRIDE_BYTES`, nested deeper than `MAX_DEPTH`, more than `MAX_VALUES` values).
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep:
        raise OverrideError(f"malformed override {text!r}: expected dotted.key=value")
    if not key or any(not part.strip() for part in key.split(".")):
        raise OverrideError(f"malformed override {text!r}: empty key (expected dotted.key=value)")
    if key.count(".") >= MAX_DEPTH:
        raise OverrideError(f"override {_clip(text)}: key has more than {MAX_DEPTH} parts")
    if len(raw.encode("utf-8", "surrogatepass")) > MAX_OVERRIDE_BYTES:
        raise OverrideError(f"override {_clip(text)}: value is longer than {MAX_OVERRIDE_BYTES // 1024} KiB")
    try:
        _, value = load_yaml(raw)
    except ReadError as exc:
        raise OverrideError(f"override {_clip(text)}: {exc.message}") from None
    except yaml.YAMLError as exc:
        detail = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise OverrideError(f"override {_clip(text)}: value is not valid YAML ({detail})") from None
    return key, value


def yaml_scalar(value: Any) -> str:
    """Text of ``value`` that `parse_override` reads back as the same value (flow YAML)."""
    if isinstance(value, float):
        text = repr(value)
        if "e" in text and "." not in text.split("e")[0]:  # PyYAML reads 1e-05 as a string
            mantissa, exp = text.split("e")
            text = f"{mantissa}.0e{exp}"
        if "e" in text and text.split("e")[1][0] not in "+-":
            mantissa, exp = text.split("e")
            text = f"{mantissa}e+{exp}"
        return text
    return json.dumps(value, separators=(",", ":"))


def _as_override(key: Any, value: Any) -> str:
    """The override text a ``(key, value)`` pair means (for the hint of a refused pair)."""
    try:
        return f"{key}={yaml_scalar(value)}"
    except (TypeError, ValueError):
        return f"{key}=..."


def normalize_overrides(overrides: str | Iterable[str] | None) -> tuple[str, ...]:
    """The overrides as a tuple of ``dotted.key=value`` strings: the one reading of every API's ``overrides``.

    A str is one override (not a sequence of one-character overrides); None is none.

    Raises
    ------
    TypeError
        ``overrides`` is not a str or an iterable of str: a ``(key, value)`` pair, a list of
        pairs or a mapping is refused with the strings to write instead
        (``('robot.m1', 3)`` -> ``'robot.m1=3'``).
    """
    what = "overrides are 'dotted.key=value' strings"
    if overrides is None:
        return ()
    if isinstance(overrides, str):
        return (overrides,)
    if isinstance(overrides, Mapping):
        hint = ", ".join(repr(_as_override(k, v)) for k, v in list(overrides.items())[:3])
        raise TypeError(f"{what}, not a mapping: write [{hint}{', ...' if len(overrides) > 3 else ''}]")
    if isinstance(overrides, (bytes, bytearray)) or not isinstance(overrides, Iterable):
        raise TypeError(f"{what} (a str or a sequence of str), not {type(overrides).__name__}")
    items = list(overrides)
    if (len(items) == 2 and isinstance(items[0], str) and "=" not in items[0]
            and not (isinstance(items[1], str) and "=" in items[1])):
        raise TypeError(f"{what}, not a (key, value) pair: write [{_as_override(*items)!r}]")
    for item in items:
        if isinstance(item, str):
            continue
        if isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], str):
            raise TypeError(f"{what}, not (key, value) pairs: write {tuple(item)!r} as {_as_override(*item)!r}")
        raise TypeError(f"{what}, not {type(item).__name__}: {item!r:.60}")
    return tuple(items)


def _literal_key(node: Mapping[str, Any], parts: Sequence[str], start: int) -> tuple[str, int] | None:
    """The key of ``node`` written with dots (a grid key, ``controller.orbit.phase``) that spells
    ``parts[start:end]``, the longest such, and ``end``; None when there is none."""
    dotted = {".".join(p.strip() for p in k.split(".")): k for k in node if isinstance(k, str) and "." in k}
    for end in range(len(parts), start + 1, -1):
        key = dotted.get(".".join(parts[start:end]))
        if key is not None:
            return key, end
    return None


def apply_override(mapping: Mapping[str, Any], key: str, value: Any) -> dict[str, Any]:
    """Return a deep copy of ``mapping`` with the dotted ``key`` set to ``value``.

    Missing (or null) intermediate mappings are created; a numeric part indexes into a
    list (``controller.poles.0``). Parts a mapping holds as one key written with dots (the
    grid's ``controller.orbit.phase:``) go to that key, so ``grid.controller.orbit.phase.num``
    changes the axis as the file spells it rather than adding a second spelling of it.
    The input is not modified.

    Raises
    ------
    OverrideError
        If a part of the path goes through something that is neither a mapping nor a
        list, or a list index is out of range.
    """
    parts = [part.strip() for part in key.split(".")]
    if not parts or any(not part for part in parts):
        raise OverrideError(f"malformed key path {key!r}")
    result = copy.deepcopy(dict(mapping))
    node: Any = result
    depth = 0
    while True:
        if isinstance(node, dict):
            part, end = _literal_key(node, parts, depth) or (parts[depth], depth + 1)
            if end == len(parts):
                node[part] = copy.deepcopy(value)
                return result
            if node.get(part) is None:
                node[part] = {}
            node, depth = node[part], end
        elif isinstance(node, list):
            part = parts[depth]
            if not part.isdigit() or int(part) >= len(node):
                where = ".".join(parts[: depth + 1])
                raise OverrideError(
                    f"cannot set {key!r}: {where!r} is not an index of a list of {len(node)}"
                )
            if depth == len(parts) - 1:
                node[int(part)] = copy.deepcopy(value)
                return result
            node, depth = node[int(part)], depth + 1
        else:
            parent = ".".join(parts[:depth])
            raise OverrideError(
                f"cannot set {key!r}: {parent!r} is {describe(node)}, not a mapping"
            )


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """``data`` with each override applied in order, and the ``(key path, override text)`` applied.

    Raises
    ------
    SpecError
        One problem (file `OVERRIDE_FILE`) per override that cannot be read or applied.
    """
    problems: list[Problem] = []
    applied: list[tuple[str, str]] = []
    merged: dict[str, Any] = dict(data)
    for text in overrides:
        try:
            key, value = parse_override(text)
            merged = apply_override(merged, key, value)
        except OverrideError as exc:
            problems.append(Problem(OVERRIDE_FILE, "", str(exc)))
            continue
        applied.append((".".join(p.strip() for p in key.split(".")), text))
    if problems:
        raise SpecError(problems)
    return merged, applied


def from_override(problem: Problem, overrides: Sequence[tuple[str, str]]) -> Problem:
    """Note on a problem which override set the offending value."""
    path = problem.key_path.replace("[", ".").replace("]", "")
    for key, text in reversed(overrides):  # the last override of a key is the one that counts
        if path and (path == key or path.startswith(key + ".") or key.startswith(path + ".")):
            return Problem(problem.file, problem.key_path,
                           f"{problem.message} (from override {text!r})")
    return problem


def _reaches(value: Any, parts: Sequence[str]) -> bool:
    """Whether ``value`` (an override's value) has something at the key path ``parts``."""
    for part in parts:
        if isinstance(value, Mapping) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        else:
            return False
    return True


def ignored_overrides(applied: Sequence[tuple[str, str]], varied: Mapping[str, str], file: str) -> list[Problem]:
    """Overrides of keys the spec varies point by point (a sweep's parameter, a grid's keys):
    each point sets the key again, so (that part of) the override would be ignored without a word."""
    problems = []
    for key, text in applied:
        for target, holder in varied.items():
            if key == target or key.startswith(target + "."):
                lead = f"varied by {holder}: the override {text!r}"
            elif target.startswith(key + ".") and _reaches(parse_override(text)[1], target[len(key) + 1:].split(".")):
                lead = f"sets {target}, which {holder} varies: that part of the override {text!r}"
            else:
                continue
            problems.append(Problem(file, key, f"{lead} would be ignored at every point; change {holder} instead"))
            break
    return problems
