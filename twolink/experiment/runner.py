"""Run an experiment spec and write its output directory.

`run_experiment` builds and simulates (``kind: simulate``), analyses orbit forces
(``kind: orbit_forces``, Figure 4) or runs every point of a sweep (``kind: sweep``), then
writes into a temporary sibling directory ``<out>.tmp-XXXX``. Only when everything has
been written is ``<out>`` replaced (old one renamed away, new one renamed in, old one
deleted); on any error or KeyboardInterrupt the temporary directory is removed and a
previous ``<out>`` is left as it was.

Output directory (files other than ``spec.yaml`` and ``summary.json`` only when the spec's
``outputs.*`` enables them):

==================== ==================================================================
``spec.yaml``        resolved spec (always)
``summary.json``     outcome, metrics, robot, spec_hash, overrides, expectations, provenance (always)
``trajectory.parquet``, ``events.json``   simulate: the dataset (``outputs.dataset``)
``recording.rrd``    simulate: Rerun recording (``outputs.recording``)
``forces.parquet``   orbit_forces: columns amplitude, t, Fx, Fy (``outputs.dataset``)
``sweep.json``, ``sweep.csv``   sweep: one row per point (always for a sweep)
``points/<i>-<value>/``   sweep: each point's own run directory
``report.md``, ``*.png``  report and the figures it shows (``outputs.report``)
==================== ==================================================================

A sweep's ``expect`` is checked against the sweep's own summary (``outcome_counts.hopped``,
``points.3.outcome`` ...); its points run without expectations. A point whose spec is valid
but cannot be built (`BuildError`) gets outcome ``build_error`` and the sweep goes on.

`rerender_report` (``twolink report RUN_DIR``) redraws the figures and report.md of a
saved run from those files without simulating; the report is byte-identical to the run's.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

import click
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from .. import __version__
from ..control.orbit_forces import FORCE_SAMPLES, amplitude_scan, force_stats
from ..control.stance import orbit_ground_force
from ..control.zero_dynamics import OrbitError, equilibrium, make_orbit
from ..model.parameters import RobotParameters
from ..model.state import Mode
from ..outputs.dataset import (
    _jsonable,
    events_records,
    read_json,
    read_trajectory,
    trajectory_from_table,
    trajectory_table,
    write_json,
)
from ..outputs.figures import (
    configuration_figure,
    forces_figure,
    forces_time_figure,
    frames_figure,
    save_figure,
    sweep_figure,
)
from ..outputs.recording import write_recording
from ..outputs.report import METRIC_UNITS, format_value, render_report
from ..sim.hybrid import simulate
from ..sim.trajectory import Trajectory
from .build import BuildError, build
from .loader import dump_resolved_yaml, sweep_points
from .metrics import SIMULATION_OUTCOMES, simulate_metrics
from .spec import ExperimentSpec

__all__ = [
    "RunResult",
    "OutputDirError",
    "RunDirError",
    "signals_as_interrupt",
    "raise_if_interrupted",
    "run_experiment",
    "rerender_report",
    "key_metrics",
    "metric_value",
    "provenance",
]

#: Most robot frames drawn in one frames figure.
MAX_FRAMES = 150
#: Package versions recorded in the provenance (distribution names).
PROVENANCE_PACKAGES = ("numpy", "scipy", "pydantic", "rerun-sdk", "matplotlib", "pyarrow")
#: Files that mark a directory as a previous run (only such directories, or empty ones, are replaced).
_RUN_MARKERS = ("summary.json", "spec.yaml")


class RunDirError(ValueError):
    """A saved run directory is incomplete or damaged (the message names the file)."""


class OutputDirError(Exception):
    """The output directory cannot be used (exists and is not a previous run, is a file, ...)."""


@dataclass
class RunResult:
    """What `run_experiment` produced.

    Attributes
    ----------
    out_dir : Path
        The output directory (as given).
    outcome : str
        The run's outcome (``slid``, ``hopped``, ``completed``, ``fell``, ...).
    summary : dict
        The contents of ``summary.json``.
    failures : list of str
        One message per failed expectation (empty when all passed).
    """

    out_dir: Path
    outcome: str
    summary: dict[str, Any]
    failures: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """True when every expectation held."""
        return not self.failures


# --------------------------------------------------------------------------- helpers


def _normalize(obj: Any, sort: bool = True) -> Any:
    """``obj`` as `write_json` + `read_json` give it back (numpy -> python, tuples -> lists,
    NaN -> None, mapping keys sorted unless ``sort`` is false)."""
    return json.loads(json.dumps(_jsonable(obj), allow_nan=False, sort_keys=sort))


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True, text=True,
            timeout=10, check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def provenance(wall_time: float | None = None, started: datetime | None = None) -> dict[str, Any]:
    """Versions of twolink, Python and the numeric packages, the git commit, wall time and UTC time."""
    commit = _git("rev-parse", "HEAD") or None
    dirty = None
    if commit:
        status = _git("status", "--porcelain", "--untracked-files=no")
        dirty = None if status is None else bool(status)
    packages = {}
    for name in PROVENANCE_PACKAGES:
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = None
    return {
        "twolink": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "packages": packages,
        "wall_time_s": None if wall_time is None else round(float(wall_time), 3),
        "timestamp_utc": (started or datetime.now(timezone.utc)).isoformat(timespec="seconds"),
    }


def metric_value(metrics: Mapping[str, Any], outcome: str, name: str) -> Any:
    """Value of an expectation's metric: ``outcome`` or a dotted path into ``metrics``.

    Path parts index nested mappings (``plan.n``) and, when numeric, lists
    (``orbits.0.min_Fy``). Missing values are None.
    """
    if name == "outcome":
        return outcome
    node: Any = metrics
    for part in name.split("."):
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.lstrip("-").isdigit() and -len(node) <= int(part) < len(node):
            node = node[int(part)]
        else:
            return None
    return node


def _condition(e: Any) -> str:
    if e.equals is not None:
        return f"= {format_value(e.equals)}"
    if e.approx is not None:
        return f"{format_value(e.approx)} ± {format_value(e.tol)}"
    if e.min is not None and e.max is not None:
        return f"in [{format_value(e.min)}, {format_value(e.max)}]"
    return f">= {format_value(e.min)}" if e.min is not None else f"<= {format_value(e.max)}"


def _check_expectations(spec: ExperimentSpec, metrics: Mapping[str, Any], outcome: str) -> list[dict[str, Any]]:
    results = []
    for e in spec.expect:
        value = metric_value(metrics, outcome, e.metric)
        message = e.check(value)
        results.append({"metric": e.metric, "condition": _condition(e), "value": value,
                        "passed": message is None, "message": message})
    return results


def key_metrics(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The few metrics worth a one-line summary, by kind and controller."""
    m = summary.get("metrics") or {}
    kind, ctype = summary.get("kind"), summary.get("controller")
    if kind == "orbit_forces":
        names = ["cone_exit_amplitude", "negative_fy_amplitude", "largest_valid_amplitude"]
    elif kind == "sweep":
        names = ["n_points", "outcome_counts"]
    elif ctype == "regulator":
        names = ["slide_count", "slide_direction", "distance_per_cycle", "max_tracking_error_theta1"]
    elif ctype == "hop":
        names = ["takeoff_time", "n", "advance", "landing_error_theta1", "landing_error_theta2"]
    else:
        names = ["t_end", "x_final", "max_foot_height", "energy_final"]
    return {n: m.get(n) for n in names if n in m}


class _Progress:
    """Throttled single-line ``\\r`` display of simulated time on stderr (TTY only)."""

    def __init__(self, label: str, t_final: float, enabled: bool, interval: float = 0.1) -> None:
        self.label, self.t_final, self.enabled, self.interval = label, t_final, enabled, interval
        self._last = 0.0
        self._t = 0.0
        self._width = 0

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


# --------------------------------------------------------------------------- output directory


def _is_replaceable(path: Path) -> bool:
    """An existing directory we may replace: empty, or a previous twolink run."""
    try:
        entries = list(path.iterdir())
    except OSError:
        return False
    return not entries or any((path / m).is_file() for m in _RUN_MARKERS)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_INTERRUPT = {"hit": False, "depth": 0}


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a signal arrived that some library swallowed (see below)."""
    if _INTERRUPT["hit"]:
        raise KeyboardInterrupt("interrupted")


@contextmanager
def signals_as_interrupt() -> Iterator[Callable[[], bool]]:
    """Turn SIGINT, SIGTERM and SIGHUP into KeyboardInterrupt and remember that one arrived.

    The staging directory is then removed on any of them, and an interrupt that some
    library swallowed (matplotlib and weakref callbacks ignore exceptions) is still noticed
    at the next `raise_if_interrupted` checkpoint and before the result is moved into
    place. A second signal does not interrupt the clean-up of the first. A signal the
    process ignores (``nohup``, background jobs) stays ignored. Only in the main thread.
    The interrupt's message is the signal's name, so callers can exit with 128 + its number.
    """

    def handler(signum: int, frame: Any) -> None:
        if _INTERRUPT["hit"]:
            return  # already interrupted: let the clean-up finish
        _INTERRUPT["hit"] = True
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {}
    if _INTERRUPT["depth"] == 0:
        _INTERRUPT["hit"] = False
    _INTERRUPT["depth"] += 1
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, handler)
    try:
        yield lambda: _INTERRUPT["hit"]
    finally:
        _INTERRUPT["depth"] -= 1
        for sig, old in previous.items():
            if old is not None:  # None: installed outside Python, cannot be restored from here
                signal.signal(sig, old)


@contextmanager
def _staging(out_dir: Path) -> Iterator[Path]:
    """A temporary sibling of ``out_dir`` that replaces it atomically when the block succeeds."""
    out = Path(os.path.abspath(out_dir))
    if out.parent == out:
        raise OutputDirError(f"{out_dir}: cannot write a run into the filesystem root")
    if out.exists() or out.is_symlink():
        if out.is_symlink() or not out.is_dir():
            raise OutputDirError(f"{out_dir}: exists and is not a directory")
        if not _is_replaceable(out):
            raise OutputDirError(
                f"{out_dir}: exists and is not a twolink run directory (no summary.json); "
                "refusing to replace it"
            )
    # The handlers are in place before the staging directory exists, so that no signal can
    # leave it behind; the result is swapped in under them too.
    with signals_as_interrupt() as interrupted:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f"{out.name}.tmp-", dir=out.parent))
        except OSError as err:
            raise OutputDirError(f"{out_dir}: cannot create the output directory: {err.strerror or err}") from None
        try:
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a run dir gets the usual mode
            yield tmp
            if interrupted():  # an interrupt swallowed inside a callback (e.g. by matplotlib)
                raise KeyboardInterrupt("interrupted")
            old = None
            if out.exists():
                old = out.parent / f"{out.name}.old-{uuid.uuid4().hex[:8]}"
                os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                if old is not None:
                    os.rename(old, out)
                raise
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


# --------------------------------------------------------------------------- simulate


def _slide_episodes(traj: Trajectory) -> list[tuple[float, float]]:
    episodes: list[tuple[float, float]] = []
    start = None
    for e in traj.events:
        if e.mode_after is Mode.SLIDE and e.mode_before is not Mode.SLIDE:
            start = float(e.t)
        elif start is not None and e.mode_before is Mode.SLIDE and e.mode_after is not Mode.SLIDE:
            episodes.append((start, float(e.t)))
            start = None
    if start is not None:
        episodes.append((start, float(traj.t[-1])))
    return episodes


def simulate_figures(
    dest: Path, traj: Trajectory, p: RobotParameters, spec: Mapping[str, Any], summary: Mapping[str, Any]
) -> list[tuple[str, str]]:
    """Draw the configuration, frames and forces-vs-time figures of a simulate run into ``dest``."""
    with warnings.catch_warnings():
        # A run that ends at its first sample (e.g. a take-off at t = 0) has a zero-width time axis.
        warnings.filterwarnings("ignore", message="Attempting to set identical low and high xlims")
        return _simulate_figures(dest, traj, p, spec, summary)


def _simulate_figures(
    dest: Path, traj: Trajectory, p: RobotParameters, spec: Mapping[str, Any], summary: Mapping[str, Any]
) -> list[tuple[str, str]]:
    ctype = spec["controller"]["type"]
    spacing = float(spec["outputs"]["frame_spacing"])
    m = summary.get("metrics") or {}
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    figures: list[tuple[str, str]] = []

    if ctype == "hop":
        fig = configuration_figure(traj, wrap=True, reference_after="equilibrium",
                                   title="Configuration variables, hopping gait (cf. paper Fig. 7)")
        caption = ("θ1 and θ2 (mod 2π) and foot x versus t; dashed: the orbit the regulator follows before "
                   "take-off and the equilibrium it steers to after landing (cf. paper Fig. 7)")
    elif ctype == "regulator":
        fig = configuration_figure(traj, title="Configuration variables, sliding gait (cf. paper Fig. 5)")
        caption = "θ1, θ2 and foot x versus t; dashed: the desired orbit (cf. paper Fig. 5)"
    else:
        fig = configuration_figure(traj, title=f"Configuration variables ({ctype} controller)")
        caption = "θ1, θ2 and foot x versus t"
    save_figure(fig, dest / "configuration.png")
    figures.append((caption, "configuration.png"))

    if ctype == "hop" and m.get("takeoff_time") is not None:
        lo = max(t0, float(m["takeoff_time"]) - 0.16)
        land = m.get("landing_time")
        hi = min(t1, float(land) + 0.4) if land is not None else t1
        what = (f"from 0.16 s before take-off to 0.4 s after landing (t = {lo:.3f} to {hi:.3f} s)"
                if land is not None else f"from 0.16 s before take-off to the end (t = {lo:.3f} to {hi:.3f} s)")
        ref = " (cf. paper Fig. 8)"
    elif ctype == "regulator" and _slide_episodes(traj):
        episodes = _slide_episodes(traj)
        k = 1 if len(episodes) >= 2 else 0
        a, b = episodes[k]
        lo, hi = max(t0, a - 2 * spacing), min(t1, b + 2 * spacing)
        what = (f"over the {'second' if k else 'first'} sliding episode (t = {a:.3f} to {b:.3f} s) "
                f"padded by two frame spacings")
        ref = " (cf. paper Fig. 6)"
    else:
        lo, hi = t0, t1
        what = "over the whole run" + (" (no hop)" if ctype == "hop" else " (no slide)" if ctype == "regulator" else "")
        ref = ""
    if (hi - lo) / spacing > MAX_FRAMES:  # a tiny spacing would draw (and take) forever
        asked, spacing = spacing, (hi - lo) / MAX_FRAMES
        what += f" (outputs.frame_spacing {asked:g} s widened to draw at most {MAX_FRAMES} frames)"
    fig = frames_figure(traj, p, spacing=spacing, t_start=lo, t_end=hi,
                        title=f"frames every {spacing:.3g} s{ref}")
    save_figure(fig, dest / "frames.png")
    figures.append((f"The robot every {spacing:.3g} s {what}{ref}", "frames.png"))

    fig = forces_time_figure(traj, p, title="Ground reaction force, cone margin and torque")
    save_figure(fig, dest / "forces_time.png")
    figures.append(("Ground reaction force Fx, Fy, friction-cone margin μs Fy − |Fx| (negative: outside the "
                    "static cone) and joint torque u versus t", "forces_time.png"))
    return figures


def _run_simulate(
    spec: ExperimentSpec, dest: Path, progress: _Progress | None
) -> tuple[dict[str, Any], list[dict[str, Any]], Trajectory, RobotParameters]:
    """Simulate ``spec`` and write its data files into ``dest``; return metrics/outcome parts."""
    setup = build(spec)
    try:
        shown = progress if progress is not None and progress.enabled else None
        traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options, progress=shown)
    finally:
        if progress is not None:
            progress.close()
    raise_if_interrupted()
    metrics, outcome = simulate_metrics(spec, setup, traj)
    p = setup.params
    records = _normalize(events_records(traj))
    table = trajectory_table(traj, p)
    if spec.outputs.dataset:
        pq.write_table(table, str(dest / "trajectory.parquet"))
        write_json(dest / "events.json", records)
    if spec.outputs.recording:
        write_recording(dest / "recording.rrd", traj, p, recording_name=spec.name)
    # Figures are drawn from the trajectory as saved (exactly what `twolink report` reads back).
    saved = trajectory_from_table(table, records)
    return {"metrics": metrics, "outcome": outcome, "message": traj.message}, records, saved, p


# --------------------------------------------------------------------------- orbit_forces


def orbit_curves(spec: ExperimentSpec) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(amplitude, t, F) of one period of each ``analysis.amplitudes`` orbit (pinned foot)."""
    p = spec.robot.to_parameters()
    phi = spec.controller.phi
    try:
        equilibrium(p, phi)
    except OrbitError as err:
        raise BuildError("controller.phi", str(err)) from None
    curves = []
    for i, a in enumerate(spec.analysis.amplitudes):
        try:
            orbit = make_orbit(p, phi, a, 0.0)
        except OrbitError as err:
            raise BuildError(f"analysis.amplitudes[{i}]", str(err)) from None
        t, F = orbit_ground_force(p, orbit, FORCE_SAMPLES)
        curves.append((float(a), t, F))
    return curves


def _scan(spec: ExperimentSpec) -> tuple[dict[str, Any], dict[str, list]]:
    """`amplitude_scan` over ``analysis.scan``, with the scan's settings in the result."""
    scan = spec.analysis.scan
    amplitudes = np.linspace(scan.min, scan.max, scan.steps)
    result, table = amplitude_scan(spec.robot.to_parameters(), spec.controller.phi, amplitudes)
    return {"scan_min": scan.min, "scan_max": scan.max, "scan_steps": scan.steps, **result}, table


def _write_forces(path: Path, curves: Sequence[tuple[float, np.ndarray, np.ndarray]]) -> None:
    cols = {"amplitude": ("rad", "orbit amplitude"), "t": ("s", "time along the orbit"),
            "Fx": ("N", "horizontal ground force on the pinned foot"),
            "Fy": ("N", "normal ground force on the pinned foot")}
    fields = [pa.field(n, pa.float64(), nullable=False, metadata={"unit": u, "description": d})
              for n, (u, d) in cols.items()]
    a = np.concatenate([np.full(len(t), amp) for amp, t, _ in curves])
    t = np.concatenate([t for _, t, _ in curves])
    F = np.concatenate([F for _, _, F in curves])
    data = {"amplitude": a, "t": t, "Fx": F[:, 0], "Fy": F[:, 1]}
    table = pa.Table.from_arrays([pa.array(data[f.name], pa.float64()) for f in fields], schema=pa.schema(fields))
    pq.write_table(table, str(path))


def _read_forces(path: Path) -> list[tuple[float, np.ndarray, np.ndarray]]:
    table = pq.read_table(str(path))
    a = table.column("amplitude").to_numpy()
    t, fx, fy = (table.column(n).to_numpy() for n in ("t", "Fx", "Fy"))
    curves = []
    for amp in dict.fromkeys(a.tolist()):
        sel = a == amp
        curves.append((float(amp), t[sel], np.column_stack([fx[sel], fy[sel]])))
    return curves


def orbit_figures(
    dest: Path, curves: Sequence[tuple[float, np.ndarray, np.ndarray]], p: RobotParameters
) -> list[tuple[str, str]]:
    """The Figure 4 plot of Fy against Fx for each orbit, into ``dest``."""
    ordered = sorted(curves, key=lambda c: c[0])
    fig = forces_figure([(f"amplitude {a:g} rad", F[:, 0], F[:, 1]) for a, _, F in ordered], p,
                        title="Constraint force on the foot along orbits (cf. paper Fig. 4)")
    save_figure(fig, dest / "forces.png")
    labels = ", ".join(f"{a:g} rad" for a, _, _ in ordered)
    return [(f"Ground force (Fx, Fy) needed to hold the foot along one period of the orbits of amplitude "
             f"{labels}, with the static friction cone Fy = |Fx|/μs (cf. paper Fig. 4)", "forces.png")]


# --------------------------------------------------------------------------- sweep

_SWEEP_COLUMNS = ("reason", "takeoff_time", "advance", "n", "landing_error_theta1", "landing_error_theta2",
                  "slide_count", "distance_per_cycle", "max_tracking_error_theta1", "x_final",
                  "energy_final", "t_end")


def _slug(value: Any) -> str:
    text = format_value(value) if not isinstance(value, str) else value
    text = "".join(c if c.isalnum() or c in ".-_" else "_" for c in text.replace(", ", ","))
    return text.strip("_")[:40] or "value"


def _sweep_metric(ctype: str, rows: Sequence[Mapping[str, Any]]) -> str:
    prefs = {"hop": ["advance", "takeoff_time"], "regulator": ["distance_per_cycle", "slide_count"]}
    for name in [*prefs.get(ctype, []), "x_final", "energy_final"]:
        if any(r.get(name) is not None for r in rows):
            return name
    return "t_end"


def sweep_figures(dest: Path, sweep: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Outcome and a key metric versus the swept value, into ``dest``."""
    rows = sweep["rows"]
    parameter = sweep["parameter"]
    values = [r["value"] for r in rows]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    xs = values if numeric else [r["index"] for r in rows]
    label = parameter if numeric else f"point index ({parameter})"
    metric = _sweep_metric(sweep.get("controller", ""), rows)
    unit = METRIC_UNITS.get(metric, "")
    fig = sweep_figure(xs, [r["outcome"] for r in rows], [r.get(metric) for r in rows],
                       parameter_label=label, metric_label=f"{metric} [{unit}]" if unit else metric,
                       title=f"Sweep of {parameter}")
    save_figure(fig, dest / "sweep.png")
    return [(f"Outcome and {metric} of each point versus {label}", "sweep.png")]


def _write_sweep_table(dest: Path, sweep: Mapping[str, Any]) -> None:
    write_json(dest / "sweep.json", sweep)
    rows = sweep["rows"]
    header = ["index", "value", "outcome", *_SWEEP_COLUMNS, "message", "dir"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow(["" if r.get(k) is None else json.dumps(r[k]) if isinstance(r.get(k), (list, dict))
                    else r[k] for k in header])
    (dest / "sweep.csv").write_text(buf.getvalue(), encoding="utf-8")


# --------------------------------------------------------------------------- summary and report


def _summary(
    spec: ExperimentSpec, outcome: str, message: str, metrics: Mapping[str, Any], robot: Mapping[str, Any],
    spec_path: str | None, overrides: Sequence[str], wall: float, started: datetime,
) -> dict[str, Any]:
    metrics = _normalize(metrics)
    expectations = _check_expectations(spec, metrics, outcome)
    return _normalize({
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
        "provenance": provenance(wall, started),
    })


def _write_report(dest: Path, summary: Mapping[str, Any], spec_dict: Mapping[str, Any],
                  events: Sequence[Mapping[str, Any]], figures: Sequence[tuple[str, str]]) -> None:
    (dest / "report.md").write_text(render_report(summary, spec_dict, events, figures), encoding="utf-8")


def _execute(
    spec: ExperimentSpec, dest: Path, *, progress: _Progress | None, spec_path: str | None,
    overrides: Sequence[str], started: datetime, t_start: float, report: bool = True,
) -> dict[str, Any]:
    """Run ``spec`` writing everything into the (new, empty) directory ``dest``; return the summary."""
    spec_dict = _normalize(spec.resolved_dict(), sort=False)  # key order as in spec.yaml
    (dest / "spec.yaml").write_text(dump_resolved_yaml(spec), encoding="utf-8")
    write_report = spec.outputs.report and report
    p = spec.robot.to_parameters()

    if spec.kind == "simulate":
        parts, records, saved, p = _run_simulate(spec, dest, progress)
        summary = _summary(spec, parts["outcome"], parts["message"], parts["metrics"], p.as_dict(),
                           spec_path, overrides, time.perf_counter() - t_start, started)
        write_json(dest / "summary.json", summary)
        if write_report:
            summary = read_json(dest / "summary.json")
            figures = simulate_figures(dest, saved, p, spec_dict, summary)
            _write_report(dest, summary, spec_dict, records, figures)
        return summary

    if spec.kind == "orbit_forces":
        curves = orbit_curves(spec)
        orbits = []
        for a, t, F in curves:
            period = float(t[-1] - t[0])
            orbits.append({"amplitude": a, "period": period, **force_stats(p, F)})
        scan, table = _scan(spec)
        metrics = {**scan, "orbits": orbits}
        if spec.outputs.dataset:
            _write_forces(dest / "forces.parquet", curves)
        summary = _summary(spec, "completed", "orbit force analysis (no simulation)", metrics, p.as_dict(),
                           spec_path, overrides, time.perf_counter() - t_start, started)
        summary["scan"] = _normalize(table)
        write_json(dest / "summary.json", summary)
        if write_report:
            summary = read_json(dest / "summary.json")
            _write_report(dest, summary, spec_dict, [], orbit_figures(dest, curves, p))
        return summary

    # sweep
    points = sweep_points(spec, spec_path or "<spec>")
    rows = []
    counts: dict[str, int] = {}
    for i, point in enumerate(points):
        raise_if_interrupted()
        value = spec.sweep.values[i]
        rel = f"points/{i}-{_slug(value)}"
        pdir = dest / rel
        pdir.mkdir(parents=True)
        point = point.model_copy(update={"expect": []})
        if progress is not None:
            progress.label = f"{spec.name} [{i + 1}/{len(points)}] {spec.sweep.parameter}={format_value(value)}"
            progress.t_final, progress._t = point.simulation.t_final, 0.0
        row: dict[str, Any] = {"index": i, "value": value}
        try:
            psum = _execute(point, pdir, progress=progress, spec_path=spec_path,
                            overrides=[*overrides, f"{spec.sweep.parameter}={json.dumps(_normalize(value))}"],
                            started=started, t_start=time.perf_counter())
        except BuildError as err:
            (pdir / "error.txt").write_text(f"{err.key}: {err.message}\n", encoding="utf-8")
            row.update({"outcome": "build_error", "message": f"{err.key}: {err.message}"})
            row.update({k: None for k in _SWEEP_COLUMNS})
        else:
            row["outcome"] = psum["outcome"]
            row.update({k: psum["metrics"].get(k) for k in _SWEEP_COLUMNS})
            row["message"] = psum["message"]
        row["dir"] = rel
        counts[row["outcome"]] = counts.get(row["outcome"], 0) + 1
        rows.append(row)
    sweep = _normalize({"parameter": spec.sweep.parameter, "controller": spec.controller.type, "rows": rows})
    _write_sweep_table(dest, sweep)
    shown = [k for k in _SWEEP_COLUMNS if k != "t_end" and any(r.get(k) is not None for r in rows)][:6]
    metrics = {
        "parameter": spec.sweep.parameter,
        "n_points": len(rows),
        "point_columns": shown,
        "outcome_counts": {o: counts.get(o, 0) for o in sorted(SIMULATION_OUTCOMES | {"build_error"} | set(counts))},
        "values_by_outcome": {o: [row["value"] for row in rows if row["outcome"] == o] for o in sorted(counts)},
        "points": [{k: r.get(k) for k in ("index", "value", "outcome", *shown, "dir")} for r in rows],
    }
    summary = _summary(spec, "completed", f"{len(rows)} points of {spec.sweep.parameter}", metrics, p.as_dict(),
                       spec_path, overrides, time.perf_counter() - t_start, started)
    write_json(dest / "summary.json", summary)
    if write_report:
        summary = read_json(dest / "summary.json")
        _write_report(dest, summary, spec_dict, [], sweep_figures(dest, read_json(dest / "sweep.json")))
    return summary


def _echo_summary(result: RunResult, verbose: bool, events: Sequence[Mapping[str, Any]]) -> None:
    s = result.summary
    click.echo(f"{s['name']}: {result.outcome}" + (f" — {s['message']}" if s.get("message") else ""))
    km = key_metrics(s)
    if km:
        click.echo("  " + ", ".join(f"{k} {format_value(v, 4)}{' ' + METRIC_UNITS[k] if METRIC_UNITS.get(k) and v is not None else ''}"
                                    for k, v in km.items()))
    exps = s.get("expectations") or []
    if exps:
        if result.failures:
            click.echo(f"  expectations: {len(exps) - len(result.failures)}/{len(exps)} passed; FAILED:")
            for f in result.failures:
                click.echo(f"    {f}")
        else:
            click.echo(f"  expectations: all {len(exps)} passed")
    if verbose and events:
        click.echo("  events:")
        for e in events:
            detail = ", ".join(f"{k} {format_value(v, 4)}" for k, v in (e.get("detail") or {}).items())
            click.echo(f"    t = {e['t']:10.6f} s  {e['kind']:<20} {e.get('mode_before') or '-':>7} -> "
                       f"{e.get('mode_after') or 'end':<7} {detail}")
    click.echo(f"  output: {result.out_dir}")


def run_experiment(
    spec: ExperimentSpec,
    out_dir: str | os.PathLike[str],
    *,
    quiet: bool = False,
    verbose: bool = False,
    spec_path: str | os.PathLike[str] | None = None,
    overrides: Sequence[str] = (),
) -> RunResult:
    """Run ``spec`` and write its outputs to ``out_dir`` (replaced atomically on success).

    Parameters
    ----------
    spec : ExperimentSpec
    out_dir : path
        Target directory. An existing one is replaced only if it is empty or a previous run.
    quiet : bool
        Print nothing (no progress, no summary).
    verbose : bool
        Also print the event table.
    spec_path, overrides
        Recorded in summary.json and the report.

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
    out_dir = Path(out_dir)
    started = datetime.now(timezone.utc)
    t_start = time.perf_counter()
    show = not quiet and sys.stderr.isatty()
    progress = _Progress(spec.name, spec.simulation.t_final, show) if spec.kind != "orbit_forces" else None
    try:
        with _staging(out_dir) as tmp:
            summary = _execute(spec, tmp, progress=progress, spec_path=None if spec_path is None else str(spec_path),
                               overrides=list(overrides), started=started, t_start=t_start)
            events = read_json(tmp / "events.json") if verbose and (tmp / "events.json").exists() else []
    finally:
        if progress is not None:
            progress.close()
    failures = [e["message"] for e in summary["expectations"] if not e["passed"]]
    result = RunResult(out_dir, summary["outcome"], summary, failures)
    if not quiet:
        _echo_summary(result, verbose, events)
    return result


# --------------------------------------------------------------------------- re-render


def rerender_report(run_dir: str | os.PathLike[str]) -> Path:
    """Redraw the figures and ``report.md`` of a saved run from its files, without simulating.

    Reads ``summary.json``, ``spec.yaml`` and, by kind, ``trajectory.parquet`` and
    ``events.json`` (simulate), ``forces.parquet`` (orbit_forces; recomputed from the spec
    when absent) or ``sweep.json`` (sweep; each point directory is re-rendered too).

    Raises
    ------
    RunDirError
        A needed file is missing or damaged (the message names it).
    """
    run_dir = Path(run_dir)

    def read(name: str, reader: Callable[[Path], Any], why_missing: str = "") -> Any:
        path = run_dir / name
        if not path.is_file():
            raise RunDirError(f"{path}: missing" + (f" ({why_missing})" if why_missing else ""))
        try:
            return reader(path)
        except Exception as err:  # noqa: BLE001 - any damage to a saved file is reported the same way
            raise RunDirError(f"{path}: cannot be read: {type(err).__name__}: {err}") from None

    summary = read("summary.json", read_json, "not a twolink run directory")
    spec_dict = read("spec.yaml", lambda f: yaml.safe_load(f.read_text(encoding="utf-8")), "not a twolink run directory")
    try:
        p = RobotParameters(**summary["robot"])
        kind = summary.get("kind", spec_dict.get("kind"))
    except (KeyError, TypeError, AttributeError) as err:
        raise RunDirError(f"{run_dir}: summary.json or spec.yaml is incomplete ({err})") from None
    events: list[dict[str, Any]] = []
    try:
        if kind == "simulate":
            events = read("events.json", read_json, "deleted, or the run had outputs.dataset: false")
            table = read("trajectory.parquet", read_trajectory, "deleted, or the run had outputs.dataset: false")
            traj = trajectory_from_table(table, events)
            figures = simulate_figures(run_dir, traj, p, spec_dict, summary)
        elif kind == "orbit_forces":
            if (run_dir / "forces.parquet").is_file():
                curves = read("forces.parquet", _read_forces)
            else:
                curves = orbit_curves(ExperimentSpec.model_validate(spec_dict))
            figures = orbit_figures(run_dir, curves, p)
        elif kind == "sweep":
            sweep = read("sweep.json", read_json)
            for row in sweep["rows"]:
                if (run_dir / row["dir"] / "summary.json").is_file():
                    rerender_report(run_dir / row["dir"])
            figures = sweep_figures(run_dir, sweep)
        else:
            raise RunDirError(f"{run_dir}: unknown kind {kind!r} in summary.json")
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, RunDirError):
            raise
        raise RunDirError(f"{run_dir}: a saved file is incomplete ({type(err).__name__}: {err})") from None
    path = run_dir / "report.md"
    path.write_text(render_report(summary, spec_dict, events, figures), encoding="utf-8")
    return path
