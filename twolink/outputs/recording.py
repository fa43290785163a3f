"""Rerun recording of a run: the animated robot, angle/rate/position/force series, phases, events.

Written with rerun-sdk 0.41. `log_run` logs a whole trajectory into a
`rerun.RecordingStream` the caller owns (a notebook's ``rr.notebook_show``, a viewer
started with ``rec.spawn()``, a file); `RunLogger` logs a run part by part as it goes
(the same code, fed consecutive pieces of a trajectory), so a connected viewer shows
it live; `write_recording` is the thin file wrapper the runner uses: a private stream
(never made the global or thread default) whose only sink is the ``.rrd`` file, so no
viewer is spawned and no port is opened.

Time-varying data goes through the columnar `rerun.send_columns` API on the
``sim_time`` timeline (a duration, in seconds); styles are logged ``static``.

Entities (SI units)
-------------------
``robot/links`` (foot-joint-tip strip), ``robot/masses`` (radius ~ sqrt(mass)),
``robot/com``, ``robot/com_path`` (static strip of the COM path so far),
``robot/contact_force`` (arrow at the foot, 1 m per total weight), ``robot/phase``
(the contact mode as a label at the foot), ``world/ground`` (static line y = 0);
``angles/{theta1,theta2}`` [rad], ``rates/{dtheta1,dtheta2}`` [rad/s], each with a
dashed ``<name>_ref`` beside it when the controller supplied a reference (NaN, a gap,
where it supplied none; the regulator's angle references are on the branch it acts on,
so the gap between a curve and its reference is the error it acts on); ``position/{x,y}`` (the foot) and
``position/{com_x,com_y}`` [m]; ``velocity/{dx,dy}`` [m/s]; ``forces/{Fx,Fy}`` [N] and ``forces/cone_margin``
(mu_s Fy - |Fx| [N], ground samples only); ``control/u`` [N m]; ``mode`` (0 stance,
1 slide, 2 flight, a step series); ``phase`` (a `rerun.StateChange` at each mode
change, drawn as labelled lanes by the "Phase" state-timeline view); ``events`` (one
text-log entry per event).

A reference is dashed by its colour: every sample carries a colour that is opaque for
the first 60 % of each dash period and transparent for the rest (rerun 0.41's
`rerun.SeriesLines` has no dash style; the viewer starts a new line segment where the
colour changes). The logged values are the reference's, sample for sample (rates
exactly, angles up to whole turns).

Rerun's 2D views draw +y downward; ``robot`` and ``world`` therefore carry a static
``Transform3D(scale=(1, -1, 1))`` so the ground is at the bottom of the view, while the
logged positions stay in the SI frame of the model (y up).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.encodings import TextLogColumn

from ..model.kinematics import MassPositions, positions
from ..model.parameters import RobotParameters
from ..model.state import Mode
from ..sim.trajectory import Event, Trajectory

PathLike = str | os.PathLike[str]
RGB = tuple[int, int, int]

TIMELINE = "sim_time"
MODE_CODES: dict[Mode, int] = {Mode.STANCE: 0, Mode.SLIDE: 1, Mode.FLIGHT: 2}
REFERENCE_NAMES = ("theta1", "theta2", "dtheta1", "dtheta2")
DASH_ON = 0.6  # opaque fraction of a dash period
DEFAULT_DASH_PERIOD = 0.05  # [s]; `log_run` scales it to the run's duration

_LINK_COLOR = (200, 200, 200)
_MASS_COLORS = ((230, 80, 60), (60, 140, 230), (60, 190, 90))  # foot, joint, tip
_COM_COLOR = (250, 200, 40)
_FORCE_COLOR = (240, 60, 200)
_GROUND_COLOR = (140, 110, 80)
_PAIR_COLORS = ((80, 160, 255), (255, 150, 40))  # theta1 / dtheta1 / x, theta2 / dtheta2 / y
_COM_COLORS = ((150, 210, 255), (255, 210, 120))  # com_x, com_y: lighter than foot x, y
_FX_COLOR, _FY_COLOR, _MARGIN_COLOR = (230, 90, 70), (140, 110, 240), (60, 200, 120)
_U_COLOR, _MODE_COLOR = (80, 200, 220), (170, 170, 170)
PHASE_COLORS: dict[Mode, RGB] = {Mode.STANCE: (150, 150, 150), Mode.SLIDE: (244, 162, 97), Mode.FLIGHT: (142, 202, 230)}


# --------------------------------------------------------------------------- low-level helpers


def _time(t: np.ndarray) -> rr.TimeColumn:
    """The ``sim_time`` index column for sample times ``t`` [s]."""
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))


def _send(rec: rr.RecordingStream, entity: str, t: np.ndarray, columns: Iterable[rr.ComponentColumn]) -> None:
    """Columnar send of ``columns`` at times ``t`` [s]; raises instead of only warning."""
    rec.send_columns(entity, indexes=[_time(t)], columns=columns, strict=True)


def _static(rec: rr.RecordingStream, entity: str, archetype: rr.AsComponents) -> None:
    """Static (timeless) log of ``archetype``; raises instead of only warning."""
    rec.log(entity, archetype, static=True, strict=True)


def _rgba(color: RGB, alpha: int = 255) -> int:
    """``color`` packed as rerun's 0xRRGGBBAA."""
    r, g, b = color
    return (r << 24) | (g << 16) | (b << 8) | alpha


def dash_colors(t: np.ndarray, color: RGB, period: float) -> np.ndarray:
    """Per-sample colours that draw a dashed line: opaque for `DASH_ON` of each ``period`` [s]."""
    on = np.mod(np.asarray(t, dtype=float) / period, 1.0) < DASH_ON
    return np.where(on, _rgba(color), _rgba(color, 0)).astype(np.uint32)


def log_series(
    rec: rr.RecordingStream,
    entity: str,
    t: np.ndarray,
    values: np.ndarray,
    *,
    name: str,
    color: RGB,
    dash_period: float | None = None,
    width: float = 1.5,
) -> None:
    """One scalar time series at ``entity``: a static style, then the samples (columnar).

    With ``dash_period`` [s] the line is dashed (per-sample colours, see `dash_colors`).
    """
    values = np.asarray(values, dtype=float)
    if dash_period is None:
        _static(rec, entity, rr.SeriesLines(names=name, colors=color, widths=width))
    else:  # the colour is temporal: a static colour would shadow it
        _static(rec, entity, rr.SeriesLines.from_fields(names=name, widths=width))
    if not values.size:
        return
    columns = list(rr.Scalars.columns(scalars=values))
    if dash_period is not None:
        columns += list(rr.SeriesLines.columns(colors=dash_colors(t, color, dash_period)))
    _send(rec, entity, t, columns)


# --------------------------------------------------------------------------- one function per quantity


def log_display_frame(rec: rr.RecordingStream) -> None:
    """Static y-flip on ``robot`` and ``world`` so rerun's y-down 2D view shows y up."""
    for entity in ("robot", "world"):
        _static(rec, entity, rr.Transform3D(scale=[1.0, -1.0, 1.0]))


def log_ground(rec: rr.RecordingStream, x_min: float, x_max: float) -> None:
    """Static ground line y = 0 from ``x_min`` to ``x_max`` [m]."""
    ground = rr.LineStrips2D([[[x_min, 0.0], [x_max, 0.0]]], colors=_GROUND_COLOR, radii=0.005)
    _static(rec, "world/ground", ground)


def log_links(rec: rr.RecordingStream, t: np.ndarray, r: MassPositions) -> None:
    """The two links as one strip foot-joint-tip per sample."""
    _static(rec, "robot/links", rr.LineStrips2D.from_fields(colors=_LINK_COLOR, radii=0.008))
    strips = np.stack([r.foot.T, r.joint.T, r.tip.T], axis=1)  # (N, 3, 2)
    if len(t):
        _send(rec, "robot/links", t, rr.LineStrips2D.columns(strips=strips))


def mass_radii(p: RobotParameters) -> np.ndarray:
    """Display radii [m] of foot, joint and tip masses: area proportional to mass."""
    masses = np.array([p.m1, p.m2, p.m3], dtype=float)
    return 0.04 * (p.l1 + p.l2) * np.sqrt(masses / masses.max())


def log_masses(rec: rr.RecordingStream, t: np.ndarray, r: MassPositions, p: RobotParameters) -> None:
    """The three point masses (radius sized by mass; colours and labels static)."""
    styles = rr.Points2D.from_fields(
        radii=mass_radii(p), colors=_MASS_COLORS, labels=["m1 foot", "m2 joint", "m3 tip"], show_labels=False
    )
    _static(rec, "robot/masses", styles)
    pts = np.stack([r.foot.T, r.joint.T, r.tip.T], axis=1).reshape(-1, 2)  # (3N, 2)
    if len(t):
        cols = rr.Points2D.columns(positions=pts).partition(np.full(len(t), 3))
        _send(rec, "robot/masses", t, cols)


def log_com(rec: rr.RecordingStream, t: np.ndarray, com: np.ndarray) -> None:
    """The centre of mass as a moving point (``com`` is (2, N))."""
    _static(rec, "robot/com", rr.Points2D.from_fields(radii=0.015, colors=_COM_COLOR))
    if len(t):
        _send(rec, "robot/com", t, rr.Points2D.columns(positions=com.T))


def log_com_path(rec: rr.RecordingStream, com: np.ndarray) -> None:
    """The centre-of-mass path ``com`` (2, N) as one static line strip (replaced on each call)."""
    if com.shape[1] >= 2:
        _static(rec, "robot/com_path", rr.LineStrips2D([com.T], colors=_COM_COLOR, radii=0.003))


def log_contact_force(
    rec: rr.RecordingStream, t: np.ndarray, foot: np.ndarray, force: np.ndarray, p: RobotParameters
) -> None:
    """Ground force as an arrow at the foot, 1 m per total weight (zero length in flight)."""
    scale = 1.0 / (p.total_mass * p.g)
    _static(rec, "robot/contact_force", rr.Arrows2D.from_fields(colors=_FORCE_COLOR, radii=0.006))
    if len(t):
        cols = rr.Arrows2D.columns(origins=foot.T, vectors=force * scale)
        _send(rec, "robot/contact_force", t, cols)


def log_phase_label(rec: rr.RecordingStream, t: np.ndarray, foot: np.ndarray, modes: Sequence[Mode]) -> None:
    """The contact mode written beside the foot in the robot view, in its lane colour (``foot`` is (2, N))."""
    _static(rec, "robot/phase", rr.Points2D.from_fields(radii=0.0, show_labels=True))
    if len(t):
        modes = [Mode(m) for m in modes]
        darker = {m: tuple(int(0.6 * c) for c in rgb) for m, rgb in PHASE_COLORS.items()}  # text on light grey
        colors = np.array([_rgba(darker[m]) for m in modes], dtype=np.uint32)
        cols = rr.Points2D.columns(positions=foot.T, labels=[m.value for m in modes], colors=colors)
        _send(rec, "robot/phase", t, cols)


def _state_pair(
    rec: rr.RecordingStream,
    group: str,
    t: np.ndarray,
    states: np.ndarray,
    references: np.ndarray,
    names: tuple[str, str],
    unit: str,
    dash_period: float,
    with_reference: Sequence[bool] | None,
) -> None:
    """Two state series at ``group/<name>`` and their references, dashed, at ``group/<name>_ref``.

    A reference is logged (NaN rows included, so its line has gaps there) where
    ``with_reference`` says so; by default where any of its samples is defined.
    """
    if with_reference is None:
        with_reference = ~np.isnan(references).all(axis=0)
    for i, (name, color) in enumerate(zip(names, _PAIR_COLORS)):
        log_series(rec, f"{group}/{name}", t, states[:, i], name=f"{name} [{unit}]", color=color, width=2.0)
        if with_reference[i]:
            log_series(
                rec, f"{group}/{name}_ref", t, references[:, i], name=f"{name} reference [{unit}]",
                color=color, dash_period=dash_period, width=1.5,
            )


def log_angles(
    rec: rr.RecordingStream,
    t: np.ndarray,
    state: np.ndarray,
    reference: np.ndarray,
    dash_period: float,
    with_reference: Sequence[bool] | None = None,
) -> None:
    """``angles/theta1``, ``angles/theta2`` [rad] and their dashed references."""
    _state_pair(rec, "angles", t, state[:, 2:4], reference[:, 0:2], ("theta1", "theta2"), "rad", dash_period,
                with_reference)


def log_rates(
    rec: rr.RecordingStream,
    t: np.ndarray,
    state: np.ndarray,
    reference: np.ndarray,
    dash_period: float,
    with_reference: Sequence[bool] | None = None,
) -> None:
    """``rates/dtheta1``, ``rates/dtheta2`` [rad/s] and their dashed references."""
    rates, ref = state[:, 6:8], reference[:, 2:4]
    _state_pair(rec, "rates", t, rates, ref, ("dtheta1", "dtheta2"), "rad/s", dash_period, with_reference)


def log_position(rec: rr.RecordingStream, t: np.ndarray, state: np.ndarray, com: np.ndarray) -> None:
    """``position/x``, ``position/y`` (the foot) and ``position/com_x``, ``position/com_y`` [m]."""
    log_series(rec, "position/x", t, state[:, 0], name="foot x [m]", color=_PAIR_COLORS[0], width=2.0)
    log_series(rec, "position/y", t, state[:, 1], name="foot y [m]", color=_PAIR_COLORS[1], width=2.0)
    log_series(rec, "position/com_x", t, com[0], name="COM x [m]", color=_COM_COLORS[0])
    log_series(rec, "position/com_y", t, com[1], name="COM y [m]", color=_COM_COLORS[1])


def log_velocity(rec: rr.RecordingStream, t: np.ndarray, state: np.ndarray) -> None:
    """``velocity/dx``, ``velocity/dy``: the foot's velocity [m/s]."""
    log_series(rec, "velocity/dx", t, state[:, 4], name="foot dx [m/s]", color=_PAIR_COLORS[0])
    log_series(rec, "velocity/dy", t, state[:, 5], name="foot dy [m/s]", color=_PAIR_COLORS[1])


def log_control(rec: rr.RecordingStream, t: np.ndarray, u: np.ndarray) -> None:
    """``control/u``: the joint torque [N m]."""
    log_series(rec, "control/u", t, u, name="u [N m]", color=_U_COLOR, width=2.0)


def log_forces(
    rec: rr.RecordingStream, t: np.ndarray, force: np.ndarray, modes: Sequence[Mode], p: RobotParameters
) -> None:
    """``forces/Fx``, ``forces/Fy`` [N] and ``forces/cone_margin`` = mu_s Fy - |Fx| [N] on the ground.

    The margin is the distance inside the static friction cone (Eq. 5); negative outside.
    """
    log_series(rec, "forces/Fx", t, force[:, 0], name="Fx [N]", color=_FX_COLOR)
    log_series(rec, "forces/Fy", t, force[:, 1], name="Fy [N]", color=_FY_COLOR)
    on_ground = np.array([Mode(m) is not Mode.FLIGHT for m in modes], dtype=bool).reshape(len(t))
    margin = p.mu_s * force[:, 1] - np.abs(force[:, 0])
    log_series(
        rec, "forces/cone_margin", t[on_ground], margin[on_ground], name="cone margin mu_s Fy - |Fx| [N]",
        color=_MARGIN_COLOR, width=2.0,
    )


def log_mode(rec: rr.RecordingStream, t: np.ndarray, modes: Sequence[Mode]) -> None:
    """``mode`` as a numeric step series: 0 stance, 1 slide, 2 flight."""
    codes = np.array([MODE_CODES[Mode(m)] for m in modes], dtype=float)
    style = rr.SeriesLines(
        names="mode (0 stance, 1 slide, 2 flight)", colors=_MODE_COLOR, interpolation_mode="StepAfter",
        visible_series=False,  # flat beside the torque; listed in the legend, a click shows it
    )
    _static(rec, "mode", style)
    if codes.size:
        _send(rec, "mode", t, rr.Scalars.columns(scalars=codes))


def mode_changes(t: np.ndarray, modes: Sequence[Mode], previous: Mode | None = None) -> tuple[np.ndarray, list[Mode]]:
    """Times [s] and modes where ``modes`` differs from the sample before (or from ``previous``)."""
    times, new = [], []
    for ti, m in zip(np.asarray(t, dtype=float), modes):
        m = Mode(m)
        if m is not previous:
            times.append(ti)
            new.append(m)
            previous = m
    return np.array(times, dtype=float), new


def log_phase(rec: rr.RecordingStream, t: np.ndarray, modes: Sequence[Mode], previous: Mode | None = None) -> None:
    """``phase``: a StateChange (stance / slide / flight) at each mode change after ``previous``."""
    _static(
        rec, "phase",
        rr.StateConfiguration(
            values=[m.value for m in PHASE_COLORS],
            colors=np.array([_rgba(c) for c in PHASE_COLORS.values()], dtype=np.uint32),
        ),
    )
    times, new = mode_changes(t, modes, previous)
    if len(times):
        _send(rec, "phase", times, rr.StateChange.columns(state=[m.value for m in new]))


def log_phase_end(rec: rr.RecordingStream, t_end: float) -> None:
    """End the last phase lane at ``t_end`` [s] (an empty state resets the lane)."""
    _send(rec, "phase", np.array([t_end]), rr.StateChange.columns(state=[""]))


def event_text(e: Event) -> str:
    """One line describing an event: kind, modes and any detail."""
    before = "-" if e.mode_before is None else e.mode_before.value
    after = "end" if e.mode_after is None else e.mode_after.value
    text = f"{e.kind}: {before} -> {after}"
    if e.detail:
        text += " (" + ", ".join(f"{k}={_fmt(v)}" for k, v in sorted(e.detail.items())) + ")"
    return text


def _fmt(v: object) -> str:
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.4g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def log_events(rec: rr.RecordingStream, events: Sequence[Event]) -> None:
    """``events``: one TextLog entry per event at its time (WARN for run-ending events)."""
    if not events:
        return
    times = np.array([e.t for e in events], dtype=float)
    texts = [event_text(e) for e in events]
    levels = [
        rr.TextLogLevel.INFO if (e.mode_after is not None or e.kind == "start") else rr.TextLogLevel.WARN
        for e in events
    ]
    _send(rec, "events", times, rr.TextLog.columns(text=texts, level=levels))


# --------------------------------------------------------------------------- layout


def blueprint() -> rrb.Blueprint:
    """The layout, in one place.

    Left: the robot over the event log. Middle: angles, rates, and the foot's position
    (a tab beside it: its velocity). Right: ground force with the cone margin, torque
    with the mode, and the phase lanes. Every time axis is linked, so zooming one zooms all.
    """
    linked = rrb.TimeAxis(link="LinkToGlobal")

    def series(name: str, origin: str, **kw: object) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            name=name, origin=origin, axis_x=linked, plot_legend=rrb.PlotLegend(corner="RightTop"), **kw
        )

    events = rrb.TextLogView(
        name="Events",
        origin="/events",
        columns=rrb.TextLogColumns(  # the entity path column would only repeat "/events"
            text_log_columns=[
                TextLogColumn("LogLevel"), TextLogColumn("Body"), TextLogColumn("EntityPath", visible=False),
            ]
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="Robot", origin="/", contents=["+ /robot/**", "+ /world/**"]),
                events,
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                series("Angles", "/angles"),
                series("Rates", "/rates"),
                rrb.Tabs(series("Foot position", "/position"), series("Foot velocity", "/velocity"), active_tab=0),
            ),
            rrb.Vertical(
                series("Ground force", "/forces"),
                series("Torque and mode", "/", contents=["+ /control/**", "+ /mode"]),
                rrb.StateTimelineView(name="Phase", origin="/phase", time_view=linked),
                row_shares=[3, 3, 1],
            ),
            column_shares=[4, 3, 3],
        ),
        collapse_panels=True,
    )


# --------------------------------------------------------------------------- whole runs and live runs


def _dash_period(t: np.ndarray) -> float:
    """About 50 dashes over the run, never fewer than 5 samples per dash."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return DEFAULT_DASH_PERIOD
    spacing = float(np.median(np.diff(t)))
    return max((t[-1] - t[0]) / 50.0, 5.0 * spacing, 1e-6)


class RunLogger:
    """Log one run into ``rec`` part by part, as it goes.

    Feed it consecutive pieces of one trajectory (`log`), each with the events that
    happened in it, then call `finish`. A stream connected to a viewer (``rec.spawn()``,
    ``rec.connect_grpc()``) shows the run growing; `log_run` is this fed one whole run.

    Parameters
    ----------
    rec : rerun.RecordingStream
        A stream the caller owns (and disconnects).
    p : RobotParameters
        Parameters of the run (geometry, masses, friction for the derived quantities).
    dash_period : float
        Period [s] of the dashes of reference lines.
    send_blueprint : bool
        Send `blueprint` as the stream's default layout.
    recording_name : str, optional
        Name shown for the recording in the viewer.

    Examples
    --------
    >>> rec = rr.RecordingStream("twolink")            # doctest: +SKIP
    >>> rec.spawn()                                     # doctest: +SKIP
    >>> live = RunLogger(rec, params)                   # doctest: +SKIP
    >>> for part in parts:                              # doctest: +SKIP
    ...     live.log(part)
    >>> live.finish()                                   # doctest: +SKIP
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        p: RobotParameters,
        *,
        dash_period: float = DEFAULT_DASH_PERIOD,
        send_blueprint: bool = True,
        recording_name: str | None = None,
    ) -> None:
        if not dash_period > 0.0:
            raise ValueError(f"dash_period must be positive, got {dash_period}")
        self.rec, self.p, self.dash_period = rec, p, float(dash_period)
        self._mode: Mode | None = None
        self._t_last: float | None = None
        self._x_range: tuple[float, float] | None = None
        self._com: list[np.ndarray] = []
        self._with_reference = np.zeros(4, dtype=bool)  # from a reference's first sample on, log all
        if recording_name is not None:
            rec.send_recording_name(recording_name)
        if send_blueprint:
            rec.send_blueprint(blueprint())
        log_display_frame(rec)

    def log(self, part: Trajectory) -> None:
        """Log the samples and events of ``part``, the piece of the run after the last one logged."""
        rec, p = self.rec, self.p
        n = len(part.t)
        t = np.asarray(part.t, dtype=float).reshape(n)
        state = np.asarray(part.state, dtype=float).reshape(n, 8)
        force = np.asarray(part.force, dtype=float).reshape(n, 2)
        reference = np.asarray(part.reference, dtype=float).reshape(n, 4)
        modes = [Mode(m) for m in part.mode]
        if n:
            r = positions(p, state.T)
            self._extend_ground(np.concatenate([r.foot[0], r.joint[0], r.tip[0]]))
            log_links(rec, t, r)
            log_masses(rec, t, r, p)
            log_com(rec, t, r.com)
            self._com.append(r.com)
            log_com_path(rec, np.concatenate(self._com, axis=1))
            log_contact_force(rec, t, r.foot, force, p)
            log_phase_label(rec, t, r.foot, modes)
            self._with_reference |= ~np.isnan(reference).all(axis=0)
            log_angles(rec, t, state, reference, self.dash_period, self._with_reference[0:2])
            log_rates(rec, t, state, reference, self.dash_period, self._with_reference[2:4])
            log_position(rec, t, state, r.com)
            log_velocity(rec, t, state)
            log_forces(rec, t, force, modes, p)
            log_control(rec, t, np.asarray(part.u, dtype=float).reshape(n))
            log_mode(rec, t, modes)
            log_phase(rec, t, modes, self._mode)
            self._mode, self._t_last = modes[-1], float(t[-1])
        log_events(rec, list(part.events))

    def finish(self) -> None:
        """End the phase lanes at the last logged sample and flush the stream."""
        if self._t_last is not None:
            log_phase_end(self.rec, self._t_last)
        self.rec.flush()

    def _extend_ground(self, xs: np.ndarray) -> None:
        """(Re-)log the ground so it reaches half a leg length (l1 + l2) past every mass logged."""
        margin = 0.5 * (self.p.l1 + self.p.l2)
        lo, hi = float(xs.min()) - margin, float(xs.max()) + margin
        if self._x_range is None or lo < self._x_range[0] or hi > self._x_range[1]:
            old = self._x_range or (lo, hi)
            self._x_range = (min(old[0], lo), max(old[1], hi))
            log_ground(self.rec, *self._x_range)


def log_run(
    rec: rr.RecordingStream,
    traj: Trajectory,
    p: RobotParameters,
    events: Sequence[Event] | None = None,
    *,
    recording_name: str | None = None,
    send_blueprint: bool = True,
    dash_period: float | None = None,
) -> None:
    """Log a whole run into ``rec``, a recording the caller owns.

    Parameters
    ----------
    rec : rerun.RecordingStream
        Any stream: one shown by ``rr.notebook_show(recording=rec)``, one connected to a
        viewer (``rec.spawn()``), one saving to a file. It is flushed, not disconnected.
    traj : Trajectory
    p : RobotParameters
        Parameters of the run.
    events : sequence of Event, optional
        The events to log; ``traj.events`` when omitted.
    recording_name : str, optional
        Name shown for the recording in the viewer.
    send_blueprint : bool
        Send `blueprint` as the stream's default layout.
    dash_period : float, optional
        Period [s] of the reference lines' dashes; about 1/50 of the run when omitted.

    Examples
    --------
    >>> rec = rr.RecordingStream("twolink")                # doctest: +SKIP
    >>> log_run(rec, traj, params)                          # doctest: +SKIP
    >>> rr.notebook_show(recording=rec)                     # doctest: +SKIP
    """
    period = _dash_period(traj.t) if dash_period is None else dash_period
    logger = RunLogger(rec, p, dash_period=period, send_blueprint=send_blueprint, recording_name=recording_name)
    part = traj if events is None else replace(traj, events=list(events))
    logger.log(part)
    logger.finish()


def write_recording(
    path: PathLike,
    traj: Trajectory,
    p: RobotParameters,
    *,
    application_id: str = "twolink",
    recording_name: str,
) -> Path:
    """Write ``traj`` to a Rerun ``.rrd`` file at ``path`` (no viewer, no network): `log_run` into a file.

    Parameters
    ----------
    path : str or PathLike
        Output file (parent directories are created).
    traj : Trajectory
    p : RobotParameters
        Parameters of the run (geometry, masses, friction for the derived quantities).
    application_id : str
        Rerun application id.
    recording_name : str
        Name shown for the recording in the viewer.

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(
        application_id, recording_id=uuid.uuid4(), make_default=False, make_thread_default=False
    )
    rec.save(path, default_blueprint=blueprint())
    try:
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        log_run(rec, traj, p, recording_name=recording_name, send_blueprint=False)
    finally:
        rec.disconnect()
    return path


__all__ = [
    "TIMELINE",
    "MODE_CODES",
    "PHASE_COLORS",
    "REFERENCE_NAMES",
    "RunLogger",
    "log_run",
    "write_recording",
    "blueprint",
    "mass_radii",
    "dash_colors",
    "mode_changes",
    "event_text",
    "log_series",
    "log_display_frame",
    "log_ground",
    "log_links",
    "log_masses",
    "log_com",
    "log_com_path",
    "log_contact_force",
    "log_phase_label",
    "log_angles",
    "log_rates",
    "log_position",
    "log_velocity",
    "log_control",
    "log_forces",
    "log_mode",
    "log_phase",
    "log_phase_end",
    "log_events",
]
