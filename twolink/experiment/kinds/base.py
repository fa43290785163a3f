"""The protocol an experiment kind follows, and what a kind hands back to the runner.

A kind turns a validated spec into data files, metrics and an outcome (`Kind.run`), draws
its figures from the data as saved (`Kind.figures`, also used by ``twolink report``, which
gets that data back with `Kind.load`), and chooses its part of the report
(`Kind.report_parts`). The runner (`twolink.experiment.runner`) does the rest for every
kind alike: the staging directory, ``spec.yaml``, ``summary.json`` with the expectations
and the provenance, and ``report.md``. `BaseKind` gives every method a default, so a new
kind overrides only what it needs; register it in `twolink.experiment.registry.KINDS`.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from ...model.parameters import RobotParameters
from ...outputs.report import ReportParts, default_parts
from ..spec import ExperimentSpec

__all__ = ["Kind", "BaseKind", "KindResult", "RunContext", "Progress", "Figures", "normalize"]

#: (caption, file name) of each figure, in display order.
Figures = list[tuple[str, str]]


def normalize(obj: Any, sort: bool = True) -> Any:
    """``obj`` as `write_json` + `read_json` give it back (numpy -> python, tuples -> lists,
    NaN -> None, mapping keys sorted unless ``sort`` is false)."""
    from ...outputs.dataset import _jsonable  # pyarrow: not needed by ``twolink validate``

    return json.loads(json.dumps(_jsonable(obj), allow_nan=False, sort_keys=sort))


@dataclass
class KindResult:
    """What `Kind.run` produced (the runner writes ``summary.json`` from it).

    Attributes
    ----------
    outcome : str
        The run's outcome (``completed``, ``hopped``, ``fell`` ...; one of `Kind.outcomes`).
    message : str
        One line on how the run ended.
    metrics : dict
        The summary's metrics (JSON-able; numpy values are converted).
    robot : dict
        The robot parameters used (`RobotParameters.as_dict`).
    data : object
        What `Kind.figures` and `Kind.report_parts` draw from: the data as saved (as
        `Kind.load` gives it back), so that a re-rendered report is byte-identical.
    events : list of dict
        The events table (``events.json`` records), printed by ``twolink -v run``.
    summary_extra : dict
        Further top-level summary entries of this kind (e.g. the orbit-force ``scan`` table).
    """

    outcome: str
    message: str
    metrics: dict[str, Any]
    robot: dict[str, Any]
    data: Any = None
    events: list[dict[str, Any]] = field(default_factory=list)
    summary_extra: dict[str, Any] = field(default_factory=dict)


class Progress:
    """Throttled single-line ``\\r`` display of simulated time on stderr (TTY only)."""

    def __init__(self, label: str, t_final: float, enabled: bool, interval: float = 0.1) -> None:
        self.label, self.t_final, self.enabled, self.interval = label, t_final, enabled, interval
        self._last = 0.0
        self._t = 0.0
        self._width = 0

    def restart(self, label: str, t_final: float) -> None:
        """Show a new run (e.g. the next point of a sweep) from t = 0."""
        self.label, self.t_final, self._t = label, t_final, 0.0

    def __call__(self, t: float) -> None:
        if not self.enabled:
            return
        self._t = max(self._t, float(t))
        now = time.monotonic()
        if now - self._last < self.interval:
            return
        self._last = now
        text = f"\r{self.label}: t = {min(self._t, self.t_final):.3f} / {self.t_final:g} s"
        self._width = max(self._width, len(text))
        sys.stderr.write(text)
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self._width:
            sys.stderr.write("\r" + " " * self._width + "\r")
            sys.stderr.flush()
            self._width = 0


@dataclass
class RunContext:
    """What the runner gives a kind's `Kind.run` besides the spec and the directory.

    Attributes
    ----------
    spec_path : str or None
        The spec file (for messages).
    overrides : list of str
        The command line's overrides (recorded in each summary).
    started : datetime
        When the run started (UTC).
    progress : Progress or None
        The progress display (None when the kind shows none).
    run_child : callable
        ``run_child(spec, dest, overrides, report=True) -> summary``: run ``spec`` as a
        child run in the new directory ``dest`` (inside the parent's staging directory),
        with its own ``spec.yaml`` and ``summary.json`` (and report and figures only when
        ``report`` and the child's ``outputs.report``). For kinds made of points (sweep).
        Raises `BuildError` when the child spec cannot be built.
    on_segment : callable or None
        ``on_segment(piece, params)``: a simulating kind hands it each piece of the
        trajectory as it is computed (``twolink.sim.hybrid.simulate``'s ``on_segment``) with
        the run's `RobotParameters`, e.g. to stream into a live Rerun viewer. None: no one listens.
    report : bool
        False when the runner writes no report for this run even if ``outputs.report`` asks
        for one (a point of a kind made of many runs): nothing need be drawn.
    """

    spec_path: str | None
    overrides: list[str]
    started: datetime
    progress: Progress | None
    run_child: Callable[..., dict[str, Any]]
    on_segment: Callable[..., None] | None = None
    report: bool = True


class Kind:
    """The protocol of an experiment kind (see `BaseKind` for the defaults).

    Attributes
    ----------
    name : str
        The ``kind:`` value.
    shows_progress : bool
        Whether the run shows the simulated-time progress line.
    outcomes : frozenset of str
        Outcomes a run of this kind can end with (checked against ``expect: outcome``).
    """

    name: str
    shows_progress: bool
    outcomes: frozenset[str]

    def check_spec(self, spec: ExperimentSpec, file: str) -> None:
        """Raise `SpecError` for problems of a schema-valid spec that only this kind can see
        (run while loading, so they are spec problems with a key path in ``file``)."""

    def check(self, spec: ExperimentSpec) -> None:
        """Raise `BuildError` when the valid ``spec`` cannot be run (``twolink validate`` refuses it)."""

    def metric_names(self, controller: str) -> frozenset[str]:
        """Top-level metric names a run of this kind with this controller type can report."""
        raise NotImplementedError

    def run_label(self, controller: str) -> str:
        """What a run of this kind is called in messages ("a <label>")."""
        raise NotImplementedError

    def run(self, spec: ExperimentSpec, dest: Path, ctx: RunContext) -> KindResult:
        """Run ``spec``, writing its data files into the new, empty directory ``dest``."""
        raise NotImplementedError

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> Any:
        """The ``data`` of `KindResult` read back from a saved run (raise `RunDirError` if damaged)."""
        raise NotImplementedError

    def child_runs(self, run_dir: Path, data: Any) -> list[Path]:
        """Directories of the child runs (made with `RunContext.run_child`) inside ``run_dir``.

        A directory named in a saved file is joined with `twolink.experiment.rundir.child_run_dir`
        (a plain relative path inside the run, or `RunDirError`)."""
        raise NotImplementedError

    def figures(self, dest: Path, data: Any, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        """Draw the figures into ``dest`` from ``data``; return (caption, file name) of each."""
        raise NotImplementedError

    def report_events(self, data: Any) -> Sequence[Mapping[str, Any]]:
        """The events table the report shows."""
        raise NotImplementedError

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        """This kind's "What was run" rows, comparison with the paper and own sections."""
        raise NotImplementedError

    def key_metrics(self, summary: Mapping[str, Any]) -> Sequence[str]:
        """Names of the few metrics worth a one-line summary (``twolink run``, the batch table)."""
        raise NotImplementedError


class BaseKind(Kind):
    """`Kind` with defaults: no progress, always runnable, outcome ``completed``, no metric
    names, nothing to load, no child runs, no figures, no events, the report parts of a
    simulated run, no key metrics."""

    shows_progress = False
    outcomes = frozenset({"completed"})

    def metric_names(self, controller: str) -> frozenset[str]:
        return frozenset()

    def run_label(self, controller: str) -> str:
        return self.name

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> Any:
        return None

    def child_runs(self, run_dir: Path, data: Any) -> list[Path]:
        return []

    def figures(self, dest: Path, data: Any, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        return []

    def report_events(self, data: Any) -> Sequence[Mapping[str, Any]]:
        return []

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        return default_parts(summary, spec_dict)

    def key_metrics(self, summary: Mapping[str, Any]) -> Sequence[str]:
        return []
