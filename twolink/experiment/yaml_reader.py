"""The bounded YAML reader of spec files: text to a plain mapping, or `SpecError` problems with line and column.

``yaml.safe_load`` made safe for untrusted specs: at most `MAX_SPEC_BYTES` read (even from a
device or pipe), `MAX_DEPTH` levels of nesting (refused while composing, long before Python's
recursion limit), `MAX_VALUES` values with aliases expanded (no "billion laughs"), no recursive
alias, no key given twice in one mapping, a scalar YAML cannot construct (``2020-13-45``) named by
its key, and a top level that is a mapping. `check_data_shape` applies the same bounds to data that
did not come from YAML (a mapping handed to the API, a spec with its overrides applied).
"""

from __future__ import annotations

import typing
from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import yaml

from .problems import Problem, SpecError, describe

__all__ = [
    "MAX_DEPTH",
    "MAX_SPEC_BYTES",
    "MAX_VALUES",
    "ReadError",
    "check_data_shape",
    "load_yaml",
    "read_spec_mapping",
    "read_spec_text",
]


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
#: Deepest nesting accepted: a value inside this many mappings or lists (the experiment specs
#: need four: ``expect[0].metric``, ``sweep.values[0][1]``). Checked while the YAML is read,
#: long before Python's recursion limit.
MAX_DEPTH = 32
#: Most values (scalars, lists and mappings, aliases expanded) in one spec; a sweep of a few
#: thousand points fits, an alias bomb ("billion laughs") does not.
MAX_VALUES = 20_000


class ReadError(Exception):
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
                raise ReadError(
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
            shown = describe(node.value) if isinstance(node, yaml.ScalarNode) else f"tagged {node.tag}"
            reason = str(exc).split(":")[0] if "int_max_str_digits" in str(exc) else str(exc)
            raise ReadError(f"cannot read the value {shown}: {reason}",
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
    ReadError
        Naming the first mapping keys of the offending value.
    """
    done: dict[int, tuple[int, int]] = {}  # id -> (height, size) of a finished container
    active: set[int] = set()

    def visit(node: Any, path: list[Any]) -> tuple[int, int]:
        if len(path) > MAX_DEPTH:
            raise ReadError(f"nested more than {MAX_DEPTH} levels deep; a spec needs only a few levels",
                            _key_prefix(path))
        kids = children(node)
        if not kids:
            return 0, 1
        key = id(node)
        if key in done:
            height, size = done[key]
            if len(path) + height > MAX_DEPTH:
                raise ReadError(f"nested more than {MAX_DEPTH} levels deep once aliases are expanded; "
                                "a spec needs only a few levels", _key_prefix(path))
            return height, size
        if key in active:
            raise ReadError("contains itself (a recursive alias); not a spec value", _key_prefix(path))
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
        raise ReadError(f"{'holds' if where else 'the spec holds'} {total:,} values (aliases expanded); "
                        f"a spec may hold at most {MAX_VALUES:,}", where)


def check_data_shape(value: Any) -> None:
    """Refuse plain data nested deeper than `MAX_DEPTH`, containing itself, or larger than `MAX_VALUES`.

    Raises
    ------
    ReadError
        Naming the first mapping keys of the offending value.
    """
    _check_shape(value, _data_children)


def load_yaml(text: str) -> tuple[yaml.Node | None, Any]:
    """Compose and construct ``text`` like ``yaml.safe_load``, within the reader's bounds.

    Returns the composed root node (``None`` for an empty text) and the value.

    Raises
    ------
    ReadError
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
        root, data = load_yaml(text)
    except ReadError as exc:
        raise SpecError([Problem(file, exc.key_path, exc.located())]) from None
    except yaml.MarkedYAMLError as exc:
        raise SpecError([Problem(file, "", _mark(exc))]) from None
    except yaml.YAMLError as exc:
        raise SpecError([Problem(file, "", f"YAML error: {exc}")]) from None
    if data is None:
        raise SpecError([Problem(file, "", "file is empty; expected a mapping of spec keys")])
    if not isinstance(data, dict):
        raise SpecError([Problem(
            file, "", f"top level must be a mapping of spec keys (got {describe(data)})"
        )])
    duplicates = _duplicate_keys(root, file) if root is not None else []
    if duplicates:
        raise SpecError(duplicates)
    return data
