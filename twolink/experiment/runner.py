"""Run one experiment spec: its kind's work inside a staged run directory, then summary and report.

`run_experiment` looks the spec's kind up in `twolink.experiment.registry`, stages the
output directory (`twolink.experiment.rundir.staging`: written into ``<out>.tmp-XXXX``, swapped
in only when complete, removed on any error or signal), writes ``spec.yaml``, lets the kind
write its data files (`Kind.run`), writes ``summary.json`` (outcome, metrics, robot,
spec_hash, overrides, expectations, provenance) and, when ``outputs.report``, the kind's
figures and ``report.md``. The same steps run for each child run of a kind made of points.

Output directory (files other than ``spec.yaml`` and ``summary.json`` only when the spec's
``outputs.*`` enables them):

==================== ==================================================================
``spec.yaml``        resolved spec (always)
``summary.json``     outcome, metrics, robot, spec_hash, overrides, expectations, warnings, provenance (always)
``trajectory.parquet``, ``events.json``   simulate: the dataset (``outputs.dataset``)
``recording.rrd``    simulate: Rerun recording (``outputs.recording``)
``forces.parquet``   orbit_forces: columns amplitude, t, Fx, Fy (``outputs.dataset``)
``sweep.json``, ``sweep.csv``   sweep: one row per point (always for a sweep)
``points/<i>-<value>/``   sweep: each point's own run directory
``report.md``, ``*.png``  report and the figures it shows (``outputs.report``)
``.twolink-run.json``   the run record: SHA-256 of every file above (`rundir.RUN_RECORD`; always, last)
==================== ==================================================================

`rerender_report` (``twolink report RUN_DIR``) redraws the figures and report.md of a
saved run from those files without simulating (`Kind.load`); the report is byte-identical
to the run's.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import click
import yaml

from ..model.parameters import RobotParameters
from ..outputs.dataset import read_json, write_json
from ..outputs.report import METRIC_UNITS, format_value, render_report
from .expectations import check_expectations, expectations_follow, outcome_failure, summary_failures
from .kinds.base import Kind, KindResult, Progress, RunContext, normalize
from .loader import SpecError, dump_resolved_yaml, load_spec
from .registry import get_kind
from .rundir import (
    PROVENANCE_PACKAGES,
    REPORT_FILE,
    RUN_RECORD,
    SPEC_FILE,
    SUMMARY_FILE,
    OutputDirError,
    RunDirError,
    provenance,
    raise_if_interrupted,
    read_run_file,
    replace_files,
    signals_as_interrupt,
    staging,
    update_run_record,
    write_run_record,
)
from .spec import ExperimentSpec
from .warmup import prune_compiled_cache
from .warnings_capture import capture_warnings, caught_warnings

__all__ = [
    "RunResult",
    "OutputDirError",
    "RunDirError",
    "signals_as_interrupt",
    "raise_if_interrupted",
    "run_experiment",
    "execute",
    "execute_result",
    "rerender_report",
    "load_run",
    "SavedRun",
    "key_metrics",
    "provenance",
    "PROVENANCE_PACKAGES",
]


@dataclass
class RunResult:
    """What `run_experiment` produced.

    Attributes
    ----------
    out_dir : Path or None
        The output directory (as given); None for a run kept in memory.
    outcome : str
        The run's outcome (``slid``, ``hopped``, ``completed``, ``fell``, ...).
    summary : dict
        The contents of ``summary.json``.
    failures : list of str
        Why the run failed: a broken outcome (`outcome_failure`) first, then one message per
        failed expectation (empty when the run passed). A run with overrides does not fail
        on the spec's expectations (they are for the spec as written): they are reported only.
    events : list of dict
        The run's event records (empty for kinds without events).
    data : object
        The kind's data as saved (`KindResult.data`, what `Kind.load` reads back).
    """

    out_dir: Path | None
    outcome: str
    summary: dict[str, Any]
    failures: list[str] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    data: Any = None

    @property
    def passed(self) -> bool:
        """True when the outcome is not a broken one (or was expected) and every expectation held."""
        return not self.failures


# --------------------------------------------------------------------------- summaries


def key_metrics(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The few metrics worth a one-line summary, as the run's kind chooses them (counts that
    are zero left out of a mapping such as a sweep's ``outcome_counts``)."""
    m = summary.get("metrics") or {}
    try:
        names = get_kind(summary.get("kind", "simulate")).key_metrics(summary)
    except KeyError:
        names = []
    return {n: ({k: v for k, v in m[n].items() if v != 0} if isinstance(m[n], Mapping) else m[n])
            for n in names if n in m}


# --------------------------------------------------------------------------- one run


def _summary(
    spec: ExperimentSpec, outcome: str, message: str, metrics: Mapping[str, Any], robot: Mapping[str, Any],
    spec_path: str | None, overrides: Sequence[str], wall: float, started: datetime,
) -> dict[str, Any]:
    metrics = normalize(metrics)
    expectations = check_expectations(spec, metrics, outcome)
    return normalize({
        "name": spec.name,
        "description": spec.description,
        "kind": spec.kind,
        "controller": spec.controller.type,
        "outcome": outcome,
        "message": message,
        "metrics": metrics,
        "robot": dict(robot),
        "spec_hash": spec.spec_hash(),
        "spec_path": None if spec_path is None else str(spec_path),
        "overrides": list(overrides),
        "expectations": expectations,
        "expectations_passed": all(e["passed"] for e in expectations),
        "warnings": caught_warnings(),
        # The spec's expectations hold for the spec as written; a run with overrides reports them only.
        "expectations_enforced": not overrides,
        "outcome_failure": outcome_failure(spec, outcome, metrics),
        "provenance": provenance(wall, started),
    })


def _write_report(kind: Kind, dest: Path, data: Any, summary: Mapping[str, Any], spec_dict: Mapping[str, Any]) -> None:
    """Draw the kind's figures from ``data`` and write ``report.md`` into ``dest``."""
    p = RobotParameters(**summary["robot"])
    figures = kind.figures(dest, data, p, spec_dict, summary)
    parts = kind.report_parts(summary, spec_dict, data)
    text = render_report(summary, spec_dict, kind.report_events(data), figures, parts)
    (dest / REPORT_FILE).write_text(text, encoding="utf-8")


def execute(
    spec: ExperimentSpec, dest: Path, *, progress: Progress | None = None, spec_path: str | None = None,
    overrides: Sequence[str] = (), started: datetime | None = None, t_start: float | None = None,
    report: bool = True,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run ``spec`` writing everything into the new, empty directory ``dest``.

    ``report`` false skips the figures and report.md even when ``outputs.report`` asks for
    them (for the points of a kind made of many runs). Returns the summary (as saved) and
    the run's event records.
    """
    summary, result = execute_result(spec, dest, progress=progress, spec_path=spec_path, overrides=overrides,
                                     started=started, t_start=t_start, report=report)
    return summary, result.events


def execute_result(
    spec: ExperimentSpec, dest: Path | None, *, progress: Progress | None = None, spec_path: str | None = None,
    overrides: Sequence[str] = (), started: datetime | None = None, t_start: float | None = None,
    report: bool = True, on_segment: Any = None,
) -> tuple[dict[str, Any], KindResult]:
    """`execute`, returning the summary (as saved) and the kind's whole `KindResult`.

    ``dest`` None keeps the run in memory and writes nothing (only for a kind with
    ``runs_without_directory``); ``on_segment`` is `RunContext.on_segment`.
    """
    started = started or datetime.now(timezone.utc)
    t_start = time.perf_counter() if t_start is None else t_start
    kind = get_kind(spec.kind)
    spec_dict = normalize(spec.resolved_dict(), sort=False)  # key order as in spec.yaml
    if dest is None and not getattr(kind, "runs_without_directory", False):
        raise ValueError(f"a {spec.kind} run needs an output directory")
    if dest is not None:
        (dest / SPEC_FILE).write_text(dump_resolved_yaml(spec), encoding="utf-8")

    def run_child(child: ExperimentSpec, child_dest: Path, child_overrides: Sequence[str],
                  report: bool = True) -> dict[str, Any]:
        with capture_warnings():  # the child's own warnings in its summary, all of them in the parent's
            child_summary = execute(child, child_dest, progress=progress, spec_path=spec_path,
                                    overrides=list(child_overrides), started=started, t_start=time.perf_counter(),
                                    report=report)[0]
        write_run_record(child_dest)  # a run directory of its own (the parent's staging writes the parent's)
        return child_summary

    ctx = RunContext(spec_path, list(overrides), started, progress, run_child, on_segment, report)
    result = kind.run(spec, dest, ctx)
    try:
        summary = _summary(spec, result.outcome, result.message, result.metrics, result.robot, spec_path,
                           overrides, time.perf_counter() - t_start, started)
        summary.update(normalize(result.summary_extra))
        if dest is None:
            return normalize(summary), result  # as write_json + read_json give it back
        write_json(dest / SUMMARY_FILE, summary)
        if spec.outputs.report and report:
            summary = read_json(dest / SUMMARY_FILE)  # the report shows exactly what was saved
            _write_report(kind, dest, result.data, summary, spec_dict)
    finally:
        # A kind may still be writing outputs in the background (the simulate kind's figures):
        # the report took them; anything left (an error, no report) is stopped here, before
        # the staging directory is swapped in or removed.
        cancel = getattr(result.data, "cancel_pending", None)
        if callable(cancel):
            cancel()
    return summary, result


def _echo_summary(result: RunResult, verbose: bool) -> None:
    s = result.summary
    click.echo(f"{s['name']}: {result.outcome}" + (f" — {s['message']}" if s.get("message") else ""))
    km = key_metrics(s)
    if km:
        click.echo("  " + ", ".join(f"{k} {format_value(v, 4)}{' ' + METRIC_UNITS[k] if METRIC_UNITS.get(k) and v is not None else ''}"
                                    for k, v in km.items()))
    if s.get("outcome_failure"):
        click.echo(f"  FAILED: {s['outcome_failure']}")
    exps = s.get("expectations") or []
    failed = [e["message"] for e in exps if not e["passed"]]
    if exps:
        if failed and not s.get("expectations_enforced", True):
            click.echo(f"  expectations: {len(exps) - len(failed)}/{len(exps)} passed; not enforced, the run has "
                       "overrides (the spec's expectations are for the spec as written); not met:")
            for f in failed:
                click.echo(f"    {f}")
        elif failed:
            click.echo(f"  expectations: {len(exps) - len(failed)}/{len(exps)} passed; FAILED:")
            for f in failed:
                click.echo(f"    {f}")
        else:
            click.echo(f"  expectations: all {len(exps)} passed")
    if verbose and result.events:
        click.echo("  events:")
        for e in result.events:
            detail = ", ".join(f"{k} {format_value(v, 4)}" for k, v in (e.get("detail") or {}).items())
            click.echo(f"    t = {e['t']:10.6f} s  {e['kind']:<20} {e.get('mode_before') or '-':>7} -> "
                       f"{e.get('mode_after') or 'end':<7} {detail}")
    if result.out_dir is not None:
        click.echo(f"  output: {result.out_dir}")


def run_experiment(
    spec: ExperimentSpec,
    out_dir: str | os.PathLike[str] | None,
    *,
    quiet: bool = False,
    verbose: bool = False,
    spec_path: str | os.PathLike[str] | None = None,
    overrides: Sequence[str] = (),
    on_segment: Any = None,
) -> RunResult:
    """Run ``spec`` and write its outputs to ``out_dir`` (replaced atomically on success).

    Parameters
    ----------
    spec : ExperimentSpec
    out_dir : path or None
        Target directory. An existing one is replaced only if it is empty or holds nothing but
        what twolink wrote there (`rundir.replace_refusal`).
        None: write nothing, keep the run in memory (`RunResult.data`; kinds with
        ``runs_without_directory`` only).
    quiet : bool
        Print nothing (no progress, no summary).
    verbose : bool
        Also print the event table.
    spec_path, overrides
        Recorded in summary.json and the report. With overrides the spec's expectations are
        checked and reported but not enforced (``expectations_enforced`` false).
    on_segment : callable, optional
        `RunContext.on_segment`: receives the trajectory's pieces as they are computed.

    Returns
    -------
    RunResult

    Raises
    ------
    BuildError
        The spec is valid but cannot be built (e.g. the orbit would put a mass under the
        ground); nothing is written.
    OutputDirError
        ``out_dir`` cannot be replaced.
    """
    out_dir = None if out_dir is None else Path(out_dir)
    started = datetime.now(timezone.utc)
    t_start = time.perf_counter()
    kind = get_kind(spec.kind)
    prune_compiled_cache()  # other source versions' numba caches, when this version's is new
    show = not quiet and sys.stderr.isatty()
    progress = Progress(spec.name, spec.simulation.t_final, show) if kind.shows_progress else None
    how = dict(progress=progress, spec_path=None if spec_path is None else str(spec_path),
               overrides=list(overrides), started=started, t_start=t_start, on_segment=on_segment)
    try:
        with capture_warnings() as caught:
            if out_dir is None:
                summary, kind_result = execute_result(spec, None, **how)
            else:
                with staging(out_dir) as tmp:
                    summary, kind_result = execute_result(spec, tmp, **how)
    finally:
        if progress is not None:
            progress.close()
        if not quiet:
            for line in caught.lines():  # recorded in summary.json; here one line each, not a library's trace
                click.echo(f"{spec.name}: warning: {line}", err=True)
    result = RunResult(out_dir, summary["outcome"], summary, summary_failures(summary), list(kind_result.events),
                       kind_result.data)
    if not quiet:
        _echo_summary(result, verbose)
    return result


# --------------------------------------------------------------------------- re-render


def _saved_spec(run_dir: Path) -> ExperimentSpec:
    """The run's ``spec.yaml`` validated by the same loader as a spec file (`RunDirError` if invalid)."""
    path = run_dir / SPEC_FILE
    if not path.is_file():
        raise RunDirError(f"{path}: missing (not a twolink run directory)")
    try:
        return load_spec(path)
    except SpecError as err:
        raise RunDirError("\n".join(str(p) for p in err.problems)) from None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return a == b


def _check_agreement(run_dir: Path, spec: ExperimentSpec, summary: Mapping[str, Any], kind: Kind) -> None:
    """Refuse a run directory whose ``summary.json`` disagrees with its ``spec.yaml``.

    Checks the name, kind, controller, robot (the same keys and values), spec_hash, that the
    outcome is one the kind can end with, the message, overrides and expectations (recomputed
    from the saved metrics), and the outcome failure.
    """
    where = f"{run_dir / SUMMARY_FILE}"

    def disagree(key: str, saved: Any, expected: Any) -> RunDirError:
        return RunDirError(f"{where}: {key} is {format_value(saved)!s} but {SPEC_FILE} gives "
                           f"{format_value(expected)!s}; the run directory's files disagree (re-run the spec)")

    if not isinstance(summary, Mapping):
        raise RunDirError(f"{where}: not a JSON object")
    robot = summary.get("robot")
    if not isinstance(robot, Mapping):
        raise RunDirError(f"{where}: robot: " + ("missing" if robot is None else "not a JSON object"))
    for key, expected in (("name", spec.name), ("kind", spec.kind), ("controller", spec.controller.type)):
        if summary.get(key) != expected:
            raise disagree(key, summary.get(key), expected)
    parameters = spec.robot.to_parameters().as_dict()
    for key, expected in parameters.items():
        if key not in robot:
            raise RunDirError(f"{where}: robot.{key}: missing")
        if not _same(robot.get(key), expected):
            raise disagree(f"robot.{key}", robot.get(key), expected)
    extra = sorted(str(k) for k in robot if k not in parameters)
    if extra:
        raise RunDirError(f"{where}: robot.{extra[0]}: not a robot parameter (the parameters are "
                          f"{', '.join(parameters)})")
    if summary.get("spec_hash") != spec.spec_hash():
        raise disagree("spec_hash", summary.get("spec_hash"), spec.spec_hash())
    outcome = summary.get("outcome")
    if not isinstance(outcome, str) or outcome not in kind.outcomes:
        raise RunDirError(f"{where}: outcome {outcome!r} is not an outcome of a {spec.kind} run")
    if not isinstance(summary.get("message", ""), str):
        raise RunDirError(f"{where}: message: not a string")
    metrics = summary.get("metrics")
    if not isinstance(metrics, Mapping):
        raise RunDirError(f"{where}: metrics: " + ("missing" if metrics is None else "not a JSON object"))
    overrides = summary.get("overrides", [])
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise RunDirError(f"{where}: overrides: not a list of strings")
    if summary.get("expectations_enforced", True) is not (not overrides):
        raise RunDirError(f"{where}: expectations_enforced does not follow from the overrides "
                          "(a run with overrides does not enforce the spec's expectations)")
    if not expectations_follow(summary.get("expectations") or [], spec, normalize(metrics), outcome):
        raise RunDirError(f"{where}: expectations do not follow from {SPEC_FILE}'s expect and the saved "
                          "metrics; the run directory's files disagree (re-run the spec)")
    if summary.get("outcome_failure") != outcome_failure(spec, outcome, normalize(metrics)):
        raise RunDirError(f"{where}: outcome_failure does not follow from the outcome and {SPEC_FILE}")


@dataclass
class SavedRun:
    """A saved run directory as `load_run` read and checked it.

    Attributes
    ----------
    run_dir : Path
    summary : dict
        ``summary.json`` (agrees with ``spec.yaml``: see `load_run`).
    spec : ExperimentSpec
        ``spec.yaml`` validated by the spec loader.
    spec_dict : dict
        ``spec.yaml`` as saved (what the kind's figures and report read).
    kind : Kind
        The run's kind.
    data : object or None
        What `Kind.load` read back (`KindResult.data`); None only for a run saved
        without its dataset when `load_run` was asked to allow that.
    """

    run_dir: Path
    summary: dict[str, Any]
    spec: ExperimentSpec
    spec_dict: dict[str, Any]
    kind: Kind
    data: Any

    @property
    def events(self) -> list[dict[str, Any]]:
        """The run's event records (empty without data, or for kinds without events)."""
        return [] if self.data is None else list(self.kind.report_events(self.data))


def load_run(run_dir: str | os.PathLike[str], *, allow_no_dataset: bool = False) -> SavedRun:
    """Read and check a saved run directory: the one loader of ``twolink report`` and `twolink.open_run`.

    Trusts nothing it reads: ``spec.yaml`` is validated by the spec loader; a
    ``summary.json`` that is not an object, or disagrees with the spec (name, kind,
    controller, robot, spec_hash, outcome, overrides, expectations), is refused; the kind's
    data files are read by `Kind.load`, which checks them.

    Parameters
    ----------
    run_dir : path
        The run directory.
    allow_no_dataset : bool
        A run saved with ``outputs.dataset: false`` whose kind cannot load without its dataset
        gives ``data`` None instead of an error.

    Raises
    ------
    RunDirError
        A needed file is missing, damaged, invalid, or disagrees with another; the message
        names the file (and the key).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunDirError(f"{run_dir}: no such run directory")
    summary = read_run_file(run_dir, SUMMARY_FILE, read_json, "not a twolink run directory")
    spec = _saved_spec(run_dir)
    spec_dict = read_run_file(run_dir, SPEC_FILE, lambda f: yaml.safe_load(f.read_text(encoding="utf-8")),
                              "not a twolink run directory")
    kind = get_kind(spec.kind)
    _check_agreement(run_dir, spec, summary, kind)
    try:
        data = kind.load(run_dir, spec_dict, summary)
    except RunDirError:
        if not (allow_no_dataset and not spec.outputs.dataset):
            raise
        data = None
    except (KeyError, TypeError, ValueError) as err:
        raise RunDirError(f"{run_dir}: a saved file is incomplete ({type(err).__name__}: {err})") from None
    return SavedRun(run_dir, summary, spec, spec_dict, kind, data)


def _child_inside(run_dir: Path, child: Path) -> Path:
    """``child`` when it is a directory inside ``run_dir`` reached through no symbolic link; else `RunDirError`."""
    try:
        rel = Path(os.path.relpath(child, run_dir))
    except ValueError:
        rel = Path("..")
    if rel.is_absolute() or not rel.parts or rel.parts[0] in ("..", "."):
        raise RunDirError(f"{child}: a child run must be a directory inside {run_dir}")
    node = run_dir
    for part in rel.parts:
        node = node / part
        if node.is_symlink():
            raise RunDirError(f"{node}: is a symbolic link; the child runs of {run_dir} must be directories "
                              "inside it (twolink makes no links)")
    return child


def _rerender(run_dir: Path, written: list[str] | None = None) -> list[str]:
    """`rerender_report`: returns the files it wrote, relative to ``run_dir``, its run record
    (when it has one, brought up to date with them) and its child runs' included.

    ``written`` collects them as they are written, so that a caller still learns them when this
    fails midway: a run whose child runs were rewritten but whose own report failed still has
    its record brought up to date with them (else it would be refused for ever as changed).
    """
    written = [] if written is None else written
    saved = load_run(run_dir)
    run_dir, kind, data = saved.run_dir, saved.kind, saved.data
    done = False
    try:
        for child in kind.child_runs(run_dir, data):
            child = _child_inside(run_dir, child)
            if (child / REPORT_FILE).is_file():  # e.g. a sweep's points only with outputs.points: full
                rel = Path(os.path.relpath(child, run_dir)).as_posix()
                theirs: list[str] = []
                try:
                    _rerender(child, theirs)
                finally:
                    written += [f"{rel}/{name}" for name in theirs]

        def write(tmp: Path) -> None:
            _write_report(kind, tmp, data, saved.summary, saved.spec_dict)
            update_run_record(run_dir, written, staged=tmp)  # renamed in last, with the report

        written += replace_files(run_dir, write)
        done = True
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, RunDirError):
            raise
        raise RunDirError(f"{run_dir}: a saved file is incomplete ({type(err).__name__}: {err})") from None
    finally:
        if not done and written:  # child runs rewritten, this run's own report not: record them still
            with contextlib.suppress(OSError):
                if update_run_record(run_dir, written):
                    written.append(RUN_RECORD)
    return written


def rerender_report(run_dir: str | os.PathLike[str]) -> Path:
    """Redraw the figures and ``report.md`` of a saved run from its files, without simulating.

    Reads ``summary.json``, ``spec.yaml`` and what the run's kind saved (`Kind.load`: e.g.
    ``trajectory.parquet`` and ``events.json``, ``forces.parquet``, ``sweep.json``); child
    runs (a sweep's points) are re-rendered too.

    Trusts nothing it reads (`load_run`): ``spec.yaml`` is validated by the spec loader, and
    a ``summary.json`` that disagrees with it (name, kind, controller, robot, spec_hash,
    outcome, expectations) is refused. Writes by staging and rename (`rundir.replace_files`):
    a report or figure replaced by a symbolic link is replaced, its target untouched; a child
    run reached through a link is refused. The run record (`rundir.RUN_RECORD`), when the run
    has one, is brought up to date with the files written.

    Raises
    ------
    RunDirError
        A needed file is missing, damaged, invalid, or disagrees with another, or a file cannot
        be written (the message names it).
    """
    _rerender(Path(run_dir))
    return Path(run_dir) / REPORT_FILE
