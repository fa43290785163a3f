"""``kind: simulate``: build the robot and controller, simulate, save the dataset and draw Figures 5-8.

Data files (by ``outputs.*``): ``trajectory.parquet`` and ``events.json`` (dataset),
``recording.rrd`` (recording). Figures: the configuration variables (Fig. 5 / Fig. 7), the
robot frames over a slide or the hop (Fig. 6 / Fig. 8) and the ground force against time,
all drawn from the trajectory as saved, which is what ``twolink report`` reads back.

pyarrow, matplotlib, rerun and the simulator are imported where they are used, so that
``twolink validate`` and ``show`` (which ask this module about a spec) do not load them.
Where forking is safe (`twolink.outputs.background.can_fork`) the figures and the recording
are written by two forked children started before the simulation, which import matplotlib
and rerun meanwhile; the run itself writes the dataset and collects both.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...model.parameters import RobotParameters
from ...model.state import Mode
from ...outputs.report import ReportParts, default_parts
from ...sim.trajectory import Trajectory
from ..build import build
from ..metrics import COMMON_METRICS, HOP_METRICS, SIMULATION_OUTCOMES, SLIDE_METRICS, TRACKING_METRICS, simulate_metrics
from ..rundir import raise_if_interrupted, read_run_file
from ..spec import ExperimentSpec
from .base import BaseKind, Figures, KindResult, RunContext, normalize

__all__ = ["KIND", "SimulateKind", "SimulateData", "simulate_figures", "draw_simulate_figures", "MAX_FRAMES"]

#: Most robot frames drawn in one frames figure.
MAX_FRAMES = 150
_NO_DATASET = "deleted, or the run had outputs.dataset: false"


def simulate(*args: Any, **kwargs: Any) -> Trajectory:
    """`twolink.sim.hybrid.simulate`, imported at the first call: ``twolink validate`` and
    ``show`` ask this module about a spec without loading the simulator."""
    from ...sim.hybrid import simulate as run

    return run(*args, **kwargs)


@dataclass
class SimulateData:
    """A simulate run's data as saved: the trajectory (from its table), the event records and
    the table itself (a ``pyarrow.Table``, as in ``trajectory.parquet``).

    ``pending_figures``: the figures being drawn in a forked process while the run writes its
    other outputs (see `SimulateKind.run`), with the arguments they are drawn from; taken by
    `SimulateKind.figures`, stopped by `cancel_pending`.
    """

    trajectory: Trajectory
    events: list[dict[str, Any]]
    table: Any = None
    pending_figures: tuple[Any, tuple] | None = None

    def cancel_pending(self) -> None:
        """Stop figures still being drawn in the background (a run that failed or draws no report)."""
        pending, self.pending_figures = self.pending_figures, None
        if pending is not None:
            pending[0].cancel()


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
) -> Figures:
    """Draw the configuration, frames and forces-vs-time figures of a simulate run into ``dest``."""
    from ...outputs.figures import save_figure

    figures: Figures = []
    for caption, file, fig in draw_simulate_figures(traj, p, spec, summary):
        save_figure(fig, dest / file)
        figures.append((caption, file))
    return figures


def draw_simulate_figures(
    traj: Trajectory, p: RobotParameters, spec: Mapping[str, Any], summary: Mapping[str, Any]
) -> list[tuple[str, str, Any]]:
    """The figures of a simulate run as (caption, file name, matplotlib Figure), not saved."""
    with warnings.catch_warnings():
        # A run that ends at its first sample (e.g. a take-off at t = 0) has a zero-width time axis.
        warnings.filterwarnings("ignore", message="Attempting to set identical low and high xlims")
        return _simulate_figures(traj, p, spec, summary)


def _simulate_figures(
    traj: Trajectory, p: RobotParameters, spec: Mapping[str, Any], summary: Mapping[str, Any]
) -> list[tuple[str, str, Any]]:
    from ...outputs.figures import configuration_figure, forces_time_figure, frame_times, frames_figure

    ctype = spec["controller"]["type"]
    spacing = float(spec["outputs"]["frame_spacing"])
    m = summary.get("metrics") or {}
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    figures: list[tuple[str, str, Any]] = []

    if ctype == "hop":
        excited = m.get("excitation_start")
        rests_first = excited is not None and excited > t0
        fig = configuration_figure(traj, wrap=True, reference_after="equilibrium", orbit_from=excited,
                                   title="Configuration variables, hopping gait (cf. paper Fig. 7)")
        entry = float(spec["controller"].get("excitation_time") or 0.0)
        caption = ("θ1 and θ2 (mod 2π) and foot x versus t; dashed: the orbit the regulator follows before "
                   + (f"take-off (joined over excitation_time = {entry:g} s from where the excitation starts) "
                      if entry > 0 else "take-off ")
                   + "and the equilibrium it steers to after landing"
                   + (f" and before the excitation starts at t = {excited:.3f} s" if rests_first else "")
                   + "; in flight, the planned θ2_d (cf. paper Fig. 7)")
    elif ctype == "regulator":
        fig = configuration_figure(traj, title="Configuration variables, sliding gait (cf. paper Fig. 5)")
        caption = "θ1, θ2 and foot x versus t; dashed: the desired orbit (cf. paper Fig. 5)"
    else:
        fig = configuration_figure(traj, title=f"Configuration variables ({ctype} controller)")
        caption = "θ1, θ2 and foot x versus t"
    figures.append((caption, "configuration.png", fig))

    if ctype == "hop" and m.get("takeoff_time") is not None:
        lo = max(t0, float(m["takeoff_time"]) - 0.16)
        land = m.get("landing_time")
        hi = min(t1, float(land) + 0.4) if land is not None else t1
        what = ("from 0.16 s before take-off to 0.4 s after landing" if land is not None
                else "from 0.16 s before take-off to the end of the run")
        ref = " (cf. paper Fig. 8)"
    elif ctype == "regulator" and _slide_episodes(traj):
        episodes = _slide_episodes(traj)
        k = 1 if len(episodes) >= 2 else 0
        a, b = episodes[k]
        lo, hi = max(t0, a - 2 * spacing), min(t1, b + 2 * spacing)
        what = (f"over the {'second' if k else 'first'} sliding episode ({a:.3f} to {b:.3f} s) "
                f"padded by two frame spacings")
        ref = " (cf. paper Fig. 6)"
    else:
        lo, hi = t0, t1
        what = "over the whole run" + (" (no hop)" if ctype == "hop" else " (no slide)" if ctype == "regulator" else "")
        ref = ""
    if (hi - lo) / spacing > MAX_FRAMES:  # a tiny spacing would draw (and take) forever
        asked, spacing = spacing, (hi - lo) / MAX_FRAMES
        what += f" (outputs.frame_spacing {asked:g} s widened to draw at most {MAX_FRAMES} frames)"
    # A window that ends where the run ends (a fall, the end of a flight) shows that last moment.
    at_end = hi >= t1
    times = frame_times(lo, hi, spacing, include_end=at_end)
    fig = frames_figure(traj, p, spacing=spacing, t_start=lo, t_end=hi, include_end=at_end,
                        title=f"frames every {spacing:.3g} s{ref}")
    shown = (f"frames at t = {times[0]:.3f} to {times[-1]:.3f} s"
             + (f", the last one at the end of the run ({summary.get('outcome', 'end')})"
                if at_end and len(times) > 1 and times[-1] - times[-2] < spacing * (1 - 1e-9) else ""))
    figures.append((f"The robot every {spacing:.3g} s {what}: {shown}{ref}", "frames.png", fig))

    fig = forces_time_figure(traj, p, title="Ground reaction force, cone margin and torque")
    figures.append(("Ground reaction force Fx, Fy, friction-cone margin μs Fy − |Fx| (negative: outside the "
                    "static cone) and joint torque u versus t", "forces_time.png", fig))
    return figures


def _figure_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """What `simulate_figures` reads of a summary."""
    return {"metrics": summary.get("metrics"), "outcome": summary.get("outcome")}


def _import_figures() -> None:
    from ...outputs import figures  # noqa: F401 - matplotlib, imported while the parent simulates


#: Niceness added to the recording's child: it has time to spare (with rerun imported, it writes
#: hop.yaml's recording in a tenth of the time the figures take to draw), so on a busy machine
#: the simulation, which both children wait for, and then the figures get the cores first.
RECORDING_NICENESS = 10


def _import_recording() -> None:
    os.nice(RECORDING_NICENESS)
    from ...outputs import recording

    # Building the layout makes rerun's first pyarrow arrays, whose conversion imports pandas
    # (when installed): all that the first write would load, loaded while the parent simulates.
    recording.blueprint()


def _write_recording(path: Path, traj: Trajectory, p: RobotParameters, name: str) -> None:
    """`twolink.outputs.recording.write_recording`, named here so that handing it to a forked
    child does not import rerun in the parent."""
    from ...outputs.recording import write_recording

    write_recording(path, traj, p, recording_name=name)


#: The preparations (imports) this process has had made in a forked child: later runs here (a
#: sweep's points with all their outputs, a batch, a loop over `twolink.run`) write in process,
#: importing those modules once, rather than in a new child that imports them again each time.
_PREPARED_IN_A_CHILD: set[str] = set()


def _worker(prepare: Any) -> Any:
    """A forked process that runs ``prepare()`` now and its work once submitted; None when
    forking is not safe here (see `twolink.outputs.background.can_fork`), fails, or this
    process already had ``prepare`` made in a child (`_PREPARED_IN_A_CHILD`)."""
    from ...outputs.background import ForkedCall, can_fork

    if prepare.__name__ in _PREPARED_IN_A_CHILD or not can_fork():
        return None
    try:
        call = ForkedCall.waiting(prepare)
    except OSError:  # no process to spare: write it here
        return None
    _PREPARED_IN_A_CHILD.add(prepare.__name__)
    return call


def _figure_worker(dest: Path | None, spec: ExperimentSpec, report: bool = True) -> Any:
    """A forked process that imports matplotlib now and draws this run's figures once they are
    submitted (`_submit_figures`); None when the run draws none (no ``outputs.report``, or the
    runner's ``report`` false) or cannot fork (`_worker`)."""
    if dest is None or not spec.outputs.report or not report:
        return None
    return _worker(_import_figures)


def _recording_worker(dest: Path | None, spec: ExperimentSpec) -> Any:
    """A forked process that imports rerun (and what its first write loads) now and writes
    ``recording.rrd`` once submitted; None when the run writes none or cannot fork (`_worker`)."""
    if dest is None or not spec.outputs.recording:
        return None
    return _worker(_import_recording)


def _submit_figures(worker: Any, dest: Path, traj: Trajectory, p: RobotParameters, spec: ExperimentSpec,
                    metrics: Mapping[str, Any], outcome: str) -> tuple[Any, tuple]:
    """Have ``worker`` draw `simulate_figures` from the spec and summary entries as the runner
    will save them; `SimulateKind.figures` checks they are what was saved before using them."""
    spec_dict = normalize(spec.resolved_dict(), sort=False)  # as the runner passes it to `figures`
    shown = _figure_summary({"metrics": normalize(metrics), "outcome": outcome})
    worker.submit(simulate_figures, dest, traj, p, spec_dict, shown)
    return worker, (dest, p, spec_dict, shown)


class SimulateKind(BaseKind):
    """One simulation of the hybrid model from the spec's initial state under its controller."""

    name = "simulate"
    shows_progress = True
    runs_without_directory = True  # `run` with dest None writes nothing (twolink.run(..., out=None))
    outcomes = SIMULATION_OUTCOMES

    def check(self, spec: ExperimentSpec) -> None:
        build(spec)

    def metric_names(self, controller: str) -> frozenset[str]:
        extra = {"regulator": TRACKING_METRICS | SLIDE_METRICS, "hop": TRACKING_METRICS | HOP_METRICS}
        return COMMON_METRICS | extra.get(controller, frozenset())

    def run_label(self, controller: str) -> str:
        return f"{controller} run"

    def run(self, spec: ExperimentSpec, dest: Path | None, ctx: RunContext) -> KindResult:
        import pyarrow.parquet as pq

        from ...outputs.dataset import events_records, trajectory_from_table, trajectory_table, write_json

        # Started first: matplotlib and rerun load in these children while we simulate.
        worker = _figure_worker(dest, spec, ctx.report)
        recorder = None
        try:
            recorder = _recording_worker(dest, spec)
            setup = build(spec)
            progress = ctx.progress
            stream = getattr(ctx, "on_segment", None)
            on_segment = None if stream is None else (lambda piece: stream(piece, setup.params))
            try:
                shown = progress if progress is not None and progress.enabled else None
                traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options,
                                progress=shown, on_segment=on_segment)
            finally:
                if progress is not None:
                    progress.close()
            raise_if_interrupted()
            metrics, outcome = simulate_metrics(spec, setup, traj)
            p = setup.params
            records = normalize(events_records(traj))
            table = trajectory_table(traj, p)
            # Figures are drawn from the trajectory as saved (exactly what `twolink report` reads back).
            saved = SimulateData(trajectory_from_table(table, records), records, table)
            if worker is not None:  # drawn beside the dataset and the recording
                saved.pending_figures = _submit_figures(worker, dest, saved.trajectory, p, spec, metrics, outcome)
            if recorder is not None:  # written beside the dataset
                recorder.submit(_write_recording, dest / "recording.rrd", traj, p, spec.name)
            if dest is not None and spec.outputs.dataset:
                pq.write_table(table, str(dest / "trajectory.parquet"))
                write_json(dest / "events.json", records)
            if recorder is not None:
                recorder.result()  # its error, if any, is this run's (as written in process)
            elif dest is not None and spec.outputs.recording:
                _write_recording(dest / "recording.rrd", traj, p, spec.name)
        except BaseException:
            try:
                if recorder is not None:
                    recorder.cancel()
            finally:  # an interrupt while the first is cancelled must not leave the second running
                if worker is not None:
                    worker.cancel()
            raise
        return KindResult(outcome, traj.message, metrics, p.as_dict(), data=saved, events=records)

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> SimulateData:
        from ...outputs.dataset import (check_event_records, check_trajectory_table, read_json, read_trajectory,
                                        trajectory_from_table)

        events = read_run_file(run_dir, "events.json", lambda f: check_event_records(read_json(f)), _NO_DATASET)
        table = read_run_file(run_dir, "trajectory.parquet", lambda f: check_trajectory_table(read_trajectory(f)),
                              _NO_DATASET)
        return SimulateData(trajectory_from_table(table, events), events, table)

    def figures(self, dest: Path, data: SimulateData, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        pending, data.pending_figures = data.pending_figures, None
        if pending is not None:
            call, drawn_from = pending
            if drawn_from == (dest, p, spec_dict, _figure_summary(summary)):
                return call.result()
            call.cancel()  # drawn from something else than what was saved: draw again
        return simulate_figures(dest, data.trajectory, p, spec_dict, summary)

    def draw_figures(self, data: SimulateData, p: RobotParameters, spec_dict: Mapping[str, Any],
                     summary: Mapping[str, Any]) -> list[tuple[str, str, Any]]:
        """`figures` as (caption, file name, matplotlib Figure) without saving them (for `twolink.Result`)."""
        return draw_simulate_figures(data.trajectory, p, spec_dict, summary)

    def report_events(self, data: SimulateData) -> Sequence[Mapping[str, Any]]:
        return data.events

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        return default_parts(summary, spec_dict)

    def key_metrics(self, summary: Mapping[str, Any]) -> Sequence[str]:
        ctype = summary.get("controller")
        if ctype == "regulator":
            return ["slide_count", "slide_direction", "distance_per_cycle", "max_tracking_error_theta1"]
        if ctype == "hop":
            return ["takeoff_time", "n", "advance", "landing_error_theta1", "landing_error_theta2"]
        return ["t_end", "x_final", "max_foot_height", "energy_final"]


KIND = SimulateKind()
