"""The package's imports run one way (model < sim < control < outputs < experiment < api, cli), without circles.

Every module under ``twolink/`` is parsed (not imported) and every import statement counts:
at module level, inside functions and under ``if TYPE_CHECKING``. Importing ``a.b.c`` also
imports the packages ``a.b`` and ``a`` (their ``__init__``), so those are edges too.

The package face, ``twolink/__init__.py``, re-exports the API (the top layer), so a module
below api and cli may not import a name from it (``from .. import __version__``) nor the
package itself (``import twolink``); the version every layer may import is
``twolink/_version.py``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import pytest

import twolink

#: Bottom to top; a module may import its own layer and the layers below it.
LAYERS = ("model", "sim", "control", "outputs", "experiment", "cli")
#: Top-level modules of a layer other than their own name: the Python API sits beside the CLI;
#: the version, which imports nothing, sits at the bottom, so that every layer may import it.
LAYER_ALIASES = {"api": "cli", "_version": "model"}
PACKAGE = "twolink"
ROOT = Path(twolink.__file__).resolve().parent


def package_sources(root: Path = ROOT) -> dict[str, str]:
    """Dotted module name -> source of every module of the package at ``root``."""
    sources = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        sources[".".join([PACKAGE, *parts])] = path.read_text(encoding="utf-8")
    return sources


def _is_package(name: str, modules: Iterable[str], sources: Mapping[str, str]) -> bool:
    return any(m.startswith(name + ".") for m in modules)


def import_statements(name: str, text: str, modules: Iterable[str]) -> Iterator[tuple[ast.Import | ast.ImportFrom, str]]:
    """Every import statement of module ``name`` (source ``text``) with the module it imports from:
    ``""`` for ``import a, b``, the absolute name of the base module for ``from . import x``."""
    here = name if _is_package(name, modules, {}) else name.rpartition(".")[0]  # where relative imports start
    for node in ast.walk(ast.parse(text, filename=name)):
        if isinstance(node, ast.Import):
            yield node, ""
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = here.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                yield node, ".".join(base_parts + ([node.module] if node.module else []))
            else:
                yield node, node.module or ""


def import_edges(sources: Mapping[str, str]) -> dict[str, set[str]]:
    """Module -> the package modules it imports (explicitly), for every import statement."""
    modules = set(sources)
    edges: dict[str, set[str]] = {m: set() for m in modules}
    for name, text in sources.items():
        for node, base in import_statements(name, text, modules):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                targets = [base]
                targets += [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
            for target in targets:
                if target != PACKAGE and not target.startswith(PACKAGE + "."):
                    continue
                if target not in modules:
                    raise AssertionError(f"{name} imports {target}, which is not a module of the package")
                edges[name].add(target)
    return edges


def implicit_edges(edges: Mapping[str, set[str]]) -> dict[str, set[str]]:
    """``edges`` plus, for each target, its parent packages that are not parents of the importer."""
    full: dict[str, set[str]] = {}
    for src, targets in edges.items():
        own = {src.rsplit(".", k)[0] for k in range(1, src.count(".") + 1)}
        full[src] = set(targets)
        for t in targets:
            parts = t.split(".")
            for k in range(1, len(parts)):
                parent = ".".join(parts[:k])
                if parent not in own and parent != src:
                    full[src].add(parent)
    return full


def layer_of(module: str) -> int | None:
    """Index in `LAYERS` of ``twolink.<layer>...``; None for the top-level package itself."""
    if module == PACKAGE:
        return None
    head = module.split(".")[1]
    head = LAYER_ALIASES.get(head, head)
    if head not in LAYERS:
        raise AssertionError(f"{module} belongs to no layer (layers: {', '.join(LAYERS)})")
    return LAYERS.index(head)


def layer_violations(edges: Mapping[str, set[str]]) -> list[str]:
    """``a imports b`` for each import of a higher layer by a lower one."""
    problems = []
    for src, targets in sorted(edges.items()):
        if src == PACKAGE:
            continue  # twolink/__init__.py may import anything (and must stay light, see below)
        for t in sorted(targets):
            low, high = layer_of(src), layer_of(t)
            if high is not None and high > low:
                problems.append(f"{src} ({LAYERS[low]}) imports {t} ({LAYERS[high]})")
    return problems


def package_face_imports(sources: Mapping[str, str]) -> list[str]:
    """``a imports ... from the package face`` for each module below api and cli that imports a
    name of ``twolink/__init__.py`` (``from .. import __version__``, ``from twolink import run``:
    a name that is not a submodule) or the package itself (``import twolink``, ``import twolink as t``).

    The face re-exports the API, the top layer, so such an import reaches up through it (and
    closes a circle through its lazy API import). ``from .. import model`` imports a submodule,
    not the face. (An absolute ``import twolink.model.x`` binds the name ``twolink`` as well;
    the package imports its own modules relatively, so it is not looked for.)
    """
    modules = set(sources)
    top = LAYERS.index("cli")
    problems = []
    for name, text in sorted(sources.items()):
        if name == PACKAGE or layer_of(name) == top:
            continue
        for node, base in import_statements(name, text, modules):
            where = f"{name} ({LAYERS[layer_of(name)]}) imports"
            if isinstance(node, ast.Import):
                if any(a.name == PACKAGE for a in node.names):
                    problems.append(f"{where} the package face (twolink/__init__.py)")
            elif base == PACKAGE:
                face = [a.name for a in node.names if f"{PACKAGE}.{a.name}" not in modules]
                if face:
                    problems.append(f"{where} {', '.join(face)} from the package face (twolink/__init__.py)")
    return problems


def import_cycles(edges: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module, or a module importing itself."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in edges.get(v, ()):
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return cycles


# --------------------------------------------------------------------------- the package


@pytest.fixture(scope="module")
def edges() -> dict[str, set[str]]:
    return import_edges(package_sources())


def test_every_module_is_in_a_layer(edges: dict[str, set[str]]) -> None:
    assert len(edges) > 30  # the walk found the package
    for module in edges:
        layer_of(module)


def test_lower_layers_do_not_import_higher_ones(edges: dict[str, set[str]]) -> None:
    assert layer_violations(edges) == []


def test_lower_layers_do_not_import_the_package_face() -> None:
    assert package_face_imports(package_sources()) == []


def test_the_version_is_written_once() -> None:
    """pyproject.toml reads the version from twolink/_version.py (which imports nothing), and the face re-exports it."""
    import tomllib

    from twolink import _version

    project = tomllib.loads((ROOT.parent / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "twolink._version.__version__"}
    assert twolink.__version__ is _version.__version__
    tree = ast.parse((ROOT / "_version.py").read_text(encoding="utf-8"))
    assert not [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]


def without_package_exports(edges: Mapping[str, set[str]]) -> dict[str, set[str]]:
    """``edges`` without the package's own lazy re-exports (its ``__getattr__`` importing twolink.api).

    ``twolink/__init__.py`` has run before any submodule is imported, and it imports the API
    only when one of its names is asked for, so those imports close no circle (the test
    below checks that they are its only imports and that none runs at module level).
    """
    return {src: set() if src == PACKAGE else set(t) for src, t in edges.items()}


def test_no_import_circles(edges: dict[str, set[str]]) -> None:
    assert import_cycles(implicit_edges(without_package_exports(edges))) == []


def test_build_and_metrics_do_not_import_each_other(edges: dict[str, set[str]]) -> None:
    build, metrics = "twolink.experiment.build", "twolink.experiment.metrics"
    assert metrics not in edges[build] and build not in edges[metrics]


def test_top_level_package_stays_light(edges: dict[str, set[str]]) -> None:
    # ``from . import api`` names the package too; the version module imports nothing (test above)
    assert edges[PACKAGE] - {PACKAGE} == {"twolink.api", "twolink._version"}
    tree = ast.parse((ROOT / "__init__.py").read_text(encoding="utf-8"))
    module_level = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    assert all(isinstance(n, ast.ImportFrom) and (n.module == "__future__" or n.level == 0 and n.module == "typing"
                                                  or n.level == 1 and n.module == "_version")
               for n in module_level), "twolink/__init__.py imports a module at import time"


def test_every_module_says_what_it_owns() -> None:
    for name, text in package_sources().items():
        doc = ast.get_docstring(ast.parse(text))
        assert doc and doc.splitlines()[0].strip(), f"{name}: no module docstring"


# --------------------------------------------------------------------------- the checker itself


def planted(extra: Mapping[str, str]) -> dict[str, set[str]]:
    """The package's edges with ``extra`` modules (name -> source) added or replaced."""
    return import_edges({**package_sources(), **extra})


def test_checker_catches_a_lower_layer_importing_a_higher_one() -> None:
    found = layer_violations(planted({"twolink.model.bad": "def f():\n    from ..sim import hybrid\n"}))
    assert found == ["twolink.model.bad (model) imports twolink.sim (sim)",
                     "twolink.model.bad (model) imports twolink.sim.hybrid (sim)"]
    typing_only = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from twolink.cli import main\n"
    assert layer_violations(planted({"twolink.outputs.bad": typing_only})) == [
        "twolink.outputs.bad (outputs) imports twolink.cli (cli)"]


def test_checker_catches_an_import_of_the_package_face() -> None:
    found = package_face_imports({**package_sources(), "twolink.experiment.bad": "from .. import __version__, model\n",
                                  "twolink.model.bad": "def f():\n    import twolink\n    from twolink import run\n"})
    assert found == [
        "twolink.experiment.bad (experiment) imports __version__ from the package face (twolink/__init__.py)",
        "twolink.model.bad (model) imports the package face (twolink/__init__.py)",
        "twolink.model.bad (model) imports run from the package face (twolink/__init__.py)"]
    # api and cli sit on top and may; a submodule or the version module is no face import
    assert package_face_imports({**package_sources(), "twolink.cli": "from . import __version__, api\n",
                                 "twolink.sim.ok": "from .. import model\nfrom .._version import __version__\n"}) == []


def test_checker_catches_circles() -> None:
    two = planted({"twolink.sim.a": "from . import b\n", "twolink.sim.b": "from .a import x\n"})
    assert ["twolink.sim.a", "twolink.sim.b"] in import_cycles(implicit_edges(two))
    # through a package's __init__: importing twolink.control.x runs twolink/control/__init__.py
    via_init = planted({"twolink.control": '"""c."""\nfrom ..sim import hybrid\n',
                        "twolink.sim.hybrid": package_sources()["twolink.sim.hybrid"] + "\nimport twolink.control.base\n"})
    assert any("twolink.control" in c and "twolink.sim.hybrid" in c for c in import_cycles(implicit_edges(via_init)))
