"""The one list of experiment kinds: each ``kind:`` name and the module that implements it.

Adding a kind is one module under ``twolink/experiment/kinds/`` (a ``KIND`` object that
follows `twolink.experiment.kinds.base.Kind`) and one line in `KINDS`. The modules are
imported by name on first use, so that the spec schema (which checks ``kind:`` against
`kind_names`) does not import the kinds, which import the spec: this module imports no
other twolink module.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["KINDS", "kind_names", "get_kind", "register", "unregister", "registered", "known_metrics", "known_outcomes"]

#: ``kind:`` name -> module defining ``KIND`` (or, for kinds registered at run time, the object).
KINDS: dict[str, Any] = {
    "simulate": "twolink.experiment.kinds.simulate",
    "orbit_forces": "twolink.experiment.kinds.orbit_forces",
    "sweep": "twolink.experiment.kinds.sweep",
    "gait": "twolink.experiment.kinds.gait",
    "map": "twolink.experiment.kinds.map",
}
_SHIPPED = frozenset(KINDS)


def kind_names() -> tuple[str, ...]:
    """The registered kind names, in registration order."""
    return tuple(KINDS)


def get_kind(name: str) -> Any:
    """The `Kind` object registered as ``name`` (its module is imported on first use).

    Raises
    ------
    KeyError
        ``name`` is not a registered kind.
    """
    entry = KINDS[name]
    if isinstance(entry, str):
        entry = importlib.import_module(entry).KIND
        KINDS[name] = entry
    return entry


def register(name: str, kind: Any) -> None:
    """Register ``kind`` (a `Kind` object or the dotted name of a module defining ``KIND``).

    For kinds that do not ship with twolink (a test's toy kind, a user's own); shipped kinds
    are listed in `KINDS`.
    """
    if name in KINDS:
        raise ValueError(f"kind {name!r} is already registered")
    KINDS[name] = kind


def unregister(name: str) -> None:
    """Remove a kind added with `register`."""
    if name in _SHIPPED:
        raise ValueError(f"kind {name!r} ships with twolink and cannot be unregistered")
    del KINDS[name]


def registered() -> dict[str, Any]:
    """The kinds added with `register` (name -> entry), e.g. to hand to worker processes."""
    return {name: entry for name, entry in KINDS.items() if name not in _SHIPPED}


def known_metrics(kind: str, controller: str) -> frozenset[str]:
    """Top-level metric names a run of this kind and controller type can report."""
    return frozenset(get_kind(kind).metric_names(controller))


def known_outcomes(kind: str) -> frozenset[str]:
    """Outcomes a run of this kind can end with."""
    return frozenset(get_kind(kind).outcomes)
