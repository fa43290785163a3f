"""Loading experiment specs from YAML, with command-line overrides and readable errors.

Every problem a user can make in a spec file (missing file, YAML syntax, wrong type,
unknown key, physically invalid value, ...) is reported as a `Problem` with the file,
the dotted key path and a one-line message, collected in a `SpecError`.
"""

from __future__ import annotations

import copy
import difflib
import json
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from types import NoneType, UnionType
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from ..outputs.yaml_text import dump_yaml
from . import registry
from .spec import CONTROLLER_TYPES, ExperimentSpec, FieldProblems

__all__ = [
    "OVERRIDE_FILE",
    "OverrideError",
    "Problem",
    "SpecError",
    "apply_override",
    "close_match",
    "dump_resolved_yaml",
    "load_spec",
    "normalize_overrides",
    "parse_override",
    "read_spec_mapping",
    "read_spec_text",
    "sweep_points",
    "validate_mapping",
    "yaml_scalar",
]

OVERRIDE_FILE = "<override>"
"""`Problem.file` of problems in a command-line override itself."""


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


class OverrideError(ValueError):
    """An override key path cannot be applied to the mapping."""


# --------------------------------------------------------------------------- overrides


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
        _, value = _load_yaml(raw)
    except _ReadError as exc:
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
                f"cannot set {key!r}: {parent!r} is {_describe(node)}, not a mapping"
            )


# --------------------------------------------------------------------------- reading


def _mark(exc: yaml.MarkedYAMLError) -> str:
    mark = exc.problem_mark or exc.context_mark
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    what = exc.problem or exc.context or "invalid YAML"
    message = f"YAML syntax error{where}: {what}"
    context = exc.context_mark
    if exc.problem and exc.context and context is not None and context is not mark:
        message += f" ({exc.context} at line {context.line + 1}, column {context.column + 1})"
    return message


#: Largest spec file read [bytes]; specs are a few hundred bytes.
MAX_SPEC_BYTES = 1 << 20
#: Largest override value read [bytes].
MAX_OVERRIDE_BYTES = 64 << 10
#: Deepest nesting accepted: a value inside this many mappings or lists (the experiment specs
#: need four: ``expect[0].metric``, ``sweep.values[0][1]``). Checked while the YAML is read,
#: long before Python's recursion limit.
MAX_DEPTH = 32
#: Most values (scalars, lists and mappings, aliases expanded) in one spec; a sweep of a few
#: thousand points fits, an alias bomb ("billion laughs") does not.
MAX_VALUES = 20_000


class _ReadError(Exception):
    """A YAML text the reader refuses: ``<file>: <key_path>: <message> (line L, column C)``."""

    def __init__(self, message: str, key_path: str = "", mark: yaml.Mark | None = None) -> None:
        super().__init__(message)
        self.message, self.key_path, self.mark = message, key_path, mark

    def located(self) -> str:
        """The message with the line and column, when known."""
        if self.mark is None:
            return self.message
        return f"{self.message} (line {self.mark.line + 1}, column {self.mark.column + 1})"


def _key_prefix(path: Sequence[Any]) -> str:
    """The leading mapping keys of a path (``robot`` for ``robot[0][0]...``)."""
    keys: list[str] = []
    for part in path:
        if not isinstance(part, str):
            break
        keys.append(part)
    return ".".join(keys[:MAX_DEPTH // 4])


class _BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses deep nesting and reports unreadable scalars.

    PyYAML composes and constructs recursively; nesting deeper than `MAX_DEPTH` is refused
    while composing, so a ``[[[[...]]]]`` of any depth ends in one clear problem instead of a
    ``RecursionError``. A scalar the constructor cannot turn into a value (the date
    ``2020-13-45``, an integer of 5000 digits) is a problem with its line, not a traceback.
    """

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._path: list[Any] = []
        self._where: dict[int, str] = {}  # id(node) -> key prefix, for construction errors

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        if parent is not None:
            self._path.append(index.value if isinstance(index, yaml.ScalarNode) else index)
        try:
            if len(self._path) > MAX_DEPTH:
                raise _ReadError(
                    f"nested more than {MAX_DEPTH} levels deep; a spec needs only a few levels",
                    _key_prefix(self._path), self.peek_event().start_mark,
                )
            node = super().compose_node(parent, index)
            self._where.setdefault(id(node), _key_prefix(self._path))
            return node
        finally:
            if parent is not None:
                self._path.pop()

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except (ValueError, TypeError, OverflowError) as exc:
            shown = _describe(node.value) if isinstance(node, yaml.ScalarNode) else f"tagged {node.tag}"
            reason = str(exc).split(":")[0] if "int_max_str_digits" in str(exc) else str(exc)
            raise _ReadError(f"cannot read the value {shown}: {reason}",
                             self._where.get(id(node), ""), node.start_mark) from None


def _yaml_children(node: Any) -> list[tuple[Any, Any]]:
    if isinstance(node, yaml.MappingNode):
        return [(k.value if isinstance(k, yaml.ScalarNode) else "?", v) for k, v in node.value]
    if isinstance(node, yaml.SequenceNode):
        return list(enumerate(node.value))
    return []


def _data_children(node: Any) -> list[tuple[Any, Any]]:
    if isinstance(node, Mapping):
        return [(k if isinstance(k, str) else repr(k), v) for k, v in node.items()]
    if isinstance(node, (list, tuple)):
        return list(enumerate(node))
    return []


def _check_shape(root: Any, children: typing.Callable[[Any], list[tuple[Any, Any]]]) -> None:
    """Refuse a value nested deeper than `MAX_DEPTH`, containing itself, or larger than `MAX_VALUES`.

    Works on composed YAML nodes and on plain data alike; aliases (shared nodes) are walked
    once, so the time is linear in the text, while the size counts them expanded (what
    validation and ``twolink show`` would otherwise build).

    Raises
    ------
    _ReadError
        Naming the first mapping keys of the offending value.
    """
    done: dict[int, tuple[int, int]] = {}  # id -> (height, size) of a finished container
    active: set[int] = set()

    def visit(node: Any, path: list[Any]) -> tuple[int, int]:
        if len(path) > MAX_DEPTH:
            raise _ReadError(f"nested more than {MAX_DEPTH} levels deep; a spec needs only a few levels",
                             _key_prefix(path))
        kids = children(node)
        if not kids:
            return 0, 1
        key = id(node)
        if key in done:
            height, size = done[key]
            if len(path) + height > MAX_DEPTH:
                raise _ReadError(f"nested more than {MAX_DEPTH} levels deep once aliases are expanded; "
                                 "a spec needs only a few levels", _key_prefix(path))
            return height, size
        if key in active:
            raise _ReadError("contains itself (a recursive alias); not a spec value", _key_prefix(path))
        active.add(key)
        height, size = 0, 1
        for part, child in kids:
            h, n = visit(child, [*path, part])
            height, size = max(height, h + 1), size + n
        active.discard(key)
        done[key] = (height, size)
        return height, size

    sizes = [(visit(child, [part])[1], part) for part, child in children(root)]
    total = 1 + sum(n for n, _ in sizes)
    if total > MAX_VALUES:
        largest, part = max(sizes, key=lambda item: item[0])
        where = part if isinstance(part, str) and 2 * largest >= total else ""
        raise _ReadError(f"{'holds' if where else 'the spec holds'} {total:,} values (aliases expanded); "
                         f"a spec may hold at most {MAX_VALUES:,}", where)


def _load_yaml(text: str) -> tuple[yaml.Node | None, Any]:
    """Compose and construct ``text`` like ``yaml.safe_load``, within the reader's bounds.

    Returns the composed root node (``None`` for an empty text) and the value.

    Raises
    ------
    _ReadError
        Nesting deeper than `MAX_DEPTH`, a recursive alias, more than `MAX_VALUES` values,
        or a scalar that cannot be constructed.
    yaml.YAMLError
        Invalid YAML.
    """
    loader = _BoundedLoader(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return None, None
        _check_shape(root, _yaml_children)
        return root, loader.construct_document(root)
    finally:
        loader.dispose()


def _duplicate_keys(root: yaml.Node, file: str) -> list[Problem]:
    """Keys given twice in one mapping (``yaml.safe_load`` silently keeps the last)."""
    problems: list[Problem] = []
    visited: set[int] = set()  # aliases share nodes; walking each once keeps nested aliases linear

    def walk(node: yaml.Node, path: list[str]) -> None:
        if id(node) in visited:
            return
        visited.add(id(node))
        if isinstance(node, yaml.MappingNode):
            seen: dict[str, int] = {}
            for key_node, value_node in node.value:
                if isinstance(key_node, yaml.ScalarNode) and key_node.value != "<<":
                    key = key_node.value
                    line = key_node.start_mark.line + 1
                    if key in seen:
                        problems.append(Problem(
                            file, ".".join([*path, key]),
                            f"duplicate key (line {line}; first given at line {seen[key]})",
                        ))
                    else:
                        seen[key] = line
                    walk(value_node, [*path, key])
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                walk(item, [*path[:-1], f"{path[-1]}[{i}]"] if path else [f"[{i}]"])

    walk(root, [])
    return problems


def _read_bounded(p: Path, file: str) -> str:
    """The file's text, reading at most `MAX_SPEC_BYTES` (+1) even from a device or pipe."""
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_SPEC_BYTES + 1)
    except OSError as exc:
        raise SpecError([Problem(file, "", f"cannot read file: {exc.strerror or exc}")]) from None
    if len(raw) > MAX_SPEC_BYTES:
        raise SpecError([Problem(file, "", f"file is larger than {MAX_SPEC_BYTES // 1024} KiB; not a spec")])
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError([Problem(file, "", "cannot read file: not UTF-8 text")]) from None


def read_spec_mapping(path: str | PathLike[str]) -> dict[str, Any]:
    """Read a spec file into a plain mapping (YAML safe load), without validating it.

    The reader is bounded: at most `MAX_SPEC_BYTES`, `MAX_DEPTH` levels of nesting and
    `MAX_VALUES` values (aliases expanded); anything beyond is a problem, not a crash.

    Raises
    ------
    SpecError
        If the file is missing or unreadable, too large, is not valid YAML, nests too deep,
        has duplicate keys, or its top level is not a mapping.
    """
    file = str(path)
    p = Path(path)
    if not p.exists():
        raise SpecError([Problem(file, "", "file not found")])
    if p.is_dir():
        raise SpecError([Problem(file, "", "is a directory, not a spec file")])
    return read_spec_text(_read_bounded(p, file), file)


def read_spec_text(text: str, file: str = "<spec>") -> dict[str, Any]:
    """Parse spec YAML ``text`` into a plain mapping, without validating it (``file`` names it in problems).

    The same bounded reader as `read_spec_mapping` (size, nesting, values).

    Raises
    ------
    SpecError
        If the text is too large, is not valid YAML, nests too deep, has duplicate keys, or
        its top level is not a mapping.
    """
    if len(text.encode("utf-8", "surrogatepass")) > MAX_SPEC_BYTES:
        raise SpecError([Problem(file, "", f"file is larger than {MAX_SPEC_BYTES // 1024} KiB; not a spec")])
    try:
        root, data = _load_yaml(text)
    except _ReadError as exc:
        raise SpecError([Problem(file, exc.key_path, exc.located())]) from None
    except yaml.MarkedYAMLError as exc:
        raise SpecError([Problem(file, "", _mark(exc))]) from None
    except yaml.YAMLError as exc:
        raise SpecError([Problem(file, "", f"YAML error: {exc}")]) from None
    if data is None:
        raise SpecError([Problem(file, "", "file is empty; expected a mapping of spec keys")])
    if not isinstance(data, dict):
        raise SpecError([Problem(
            file, "", f"top level must be a mapping of spec keys (got {_describe(data)})"
        )])
    duplicates = _duplicate_keys(root, file) if root is not None else []
    if duplicates:
        raise SpecError(duplicates)
    return data


# --------------------------------------------------------------------------- validation


def _describe(value: Any) -> str:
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
    got = f"(got {_describe(err.get('input'))})"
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


def _problems(exc: ValidationError, file: str) -> list[Problem]:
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


def _from_override(problem: Problem, overrides: Sequence[tuple[str, str]]) -> Problem:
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


def _ignored_overrides(applied: Sequence[tuple[str, str]], varied: Mapping[str, str], file: str) -> list[Problem]:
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
        _check_shape(data, _data_children)
    except _ReadError as exc:
        raise SpecError([Problem(file, exc.key_path, exc.message)]) from None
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
    if applied:
        try:  # an override's key path and value are each bounded, but not their sum
            _check_shape(merged, _data_children)
        except _ReadError as exc:
            raise SpecError([_from_override(Problem(file, exc.key_path, exc.message), applied)]) from None
    try:
        spec = ExperimentSpec.model_validate(merged)
    except ValidationError as exc:
        raise SpecError([_from_override(p, applied) for p in _problems(exc, file)]) from None
    except ArithmeticError as exc:  # the bounds on each value are meant to make this unreachable
        raise SpecError([Problem(file, "", f"values too extreme to compute with ({type(exc).__name__}: {exc})")]) from None
    kind = registry.get_kind(spec.kind)
    kind.check_spec(spec, file)
    varied_keys = getattr(kind, "varied_keys", None)
    if applied and varied_keys is not None:
        ignored = _ignored_overrides(applied, varied_keys(spec, file), file)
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


def sweep_points(spec: ExperimentSpec, file: str = "<spec>") -> list[ExperimentSpec]:
    """The specs of a sweep: one per value, with ``kind: simulate`` and no ``sweep``.

    Each point is the resolved spec with ``sweep.parameter`` set to the value (as by
    `apply_override`); names are unchanged.

    Raises
    ------
    ValueError
        If ``spec`` is not a sweep.
    SpecError
        If some value makes an invalid spec (key path ``sweep.values[i]``).
    """
    if spec.kind != "sweep" or spec.sweep is None:
        raise ValueError("not a sweep spec")
    base = spec.resolved_dict()
    base["kind"] = "simulate"
    base["sweep"] = None
    points: list[ExperimentSpec] = []
    problems: list[Problem] = []
    parameter = spec.sweep.parameter
    for i, value in enumerate(spec.sweep.values):
        try:
            points.append(ExperimentSpec.model_validate(apply_override(base, parameter, value)))
        except OverrideError as exc:
            problems.append(Problem(file, f"sweep.values[{i}]", str(exc)))
        except ValidationError as exc:
            for p in _problems(exc, file):
                where = f"{p.key_path}: " if p.key_path else ""
                problems.append(Problem(
                    file, f"sweep.values[{i}]",
                    f"with {parameter} = {_describe(value)}: {where}{p.message}",
                ))
    if problems:
        raise SpecError(problems)
    return points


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
