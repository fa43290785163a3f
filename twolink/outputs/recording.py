"""Rerun recording (``.rrd``) of a trajectory: the animated robot, state and force series, events.

Written with rerun-sdk 0.41 through a private `rerun.RecordingStream` (never made the
global or thread default) whose only sink is the file: no viewer is spawned and no port
is opened. Time-varying data goes through the columnar `rerun.send_columns` API on the
``sim_time`` timeline (a duration, in seconds); constant data is logged ``static``.

Entities
--------
``robot/links`` (foot-joint-tip line strip), ``robot/masses`` (points, radius ~ sqrt(mass)),
``robot/com`` (point), ``robot/com_path`` (static strip of the whole COM path),
``robot/contact_force`` (arrow at the foot, 1 m per total weight), ``world/ground`` (static
line y = 0), ``states/<name>`` for the 8 state components, ``reference/<name>`` when the
controller supplied a reference, ``control/u``, ``forces/Fx``, ``forces/Fy``,
``forces/cone_margin`` (mu_s Fy - |Fx|, ground-contact samples only), ``mode``
(0 stance, 1 slide, 2 flight) and ``events`` (one text-log entry per event).

Rerun's 2D views draw +y downward; ``robot`` and ``world`` therefore carry a static
``Transform3D(scale=(1, -1, 1))`` so the ground is at the bottom of the view, while the
logged positions stay in the SI frame of the model (y up).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..model.kinematics import MassPositions, positions
from ..model.parameters import RobotParameters
from ..model.state import STATE_NAMES, Mode
from ..sim.trajectory import Event, Trajectory

PathLike = str | os.PathLike[str]

TIMELINE = "sim_time"
MODE_CODES: dict[Mode, int] = {Mode.STANCE: 0, Mode.SLIDE: 1, Mode.FLIGHT: 2}
REFERENCE_NAMES = ("theta1", "theta2", "dtheta1", "dtheta2")

_LINK_COLOR = (200, 200, 200)
_MASS_COLORS = ((230, 80, 60), (60, 140, 230), (60, 190, 90))  # foot, joint, tip
_COM_COLOR = (250, 200, 40)
_FORCE_COLOR = (240, 60, 200)
_GROUND_COLOR = (140, 110, 80)
_REF_COLOR = (255, 140, 0)


def _time(t: np.ndarray) -> rr.TimeColumn:
    """The ``sim_time`` index column for sample times ``t`` [s]."""
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))


def _send(rec: rr.RecordingStream, entity: str, t: np.ndarray, columns: Iterable[rr.ComponentColumn]) -> None:
    """Columnar send of ``columns`` at times ``t`` [s]; raises instead of only warning."""
    rec.send_columns(entity, indexes=[_time(t)], columns=columns, strict=True)


def _static(rec: rr.RecordingStream, entity: str, archetype: rr.AsComponents) -> None:
    """Static (timeless) log of ``archetype``; raises instead of only warning."""
    rec.log(entity, archetype, static=True, strict=True)


def log_scalar_series(
    rec: rr.RecordingStream,
    entity: str,
    t: np.ndarray,
    values: np.ndarray,
    *,
    name: str | None = None,
    color: tuple[int, int, int] | None = None,
) -> None:
    """One scalar time series at ``entity`` (columnar), with a static series style."""
    values = np.asarray(values, dtype=float)
    _static(rec, entity, rr.SeriesLines(names=name or entity.rsplit("/", 1)[-1], colors=color))
    if values.size:
        _send(rec, entity, t, rr.Scalars.columns(scalars=values))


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
    """The whole centre-of-mass path as one static line strip."""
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


def log_states(rec: rr.RecordingStream, t: np.ndarray, state: np.ndarray) -> None:
    """``states/<name>`` for each of the 8 state components."""
    for i, name in enumerate(STATE_NAMES):
        log_scalar_series(rec, f"states/{name}", t, state[:, i], name=name)


def log_reference(rec: rr.RecordingStream, t: np.ndarray, reference: np.ndarray) -> None:
    """``reference/<name>`` for the controller reference, at the samples where it is defined."""
    for i, name in enumerate(REFERENCE_NAMES):
        ok = ~np.isnan(reference[:, i])
        if ok.any():
            entity = f"reference/{name}"
            log_scalar_series(rec, entity, t[ok], reference[ok, i], name=f"{name}_ref", color=_REF_COLOR)


def log_control(rec: rr.RecordingStream, t: np.ndarray, u: np.ndarray) -> None:
    """``control/u``: the joint torque [N m]."""
    log_scalar_series(rec, "control/u", t, u, name="u [N m]")


def log_forces(
    rec: rr.RecordingStream, t: np.ndarray, force: np.ndarray, modes: list[Mode], p: RobotParameters
) -> None:
    """``forces/Fx``, ``forces/Fy`` [N] and ``forces/cone_margin`` = mu_s Fy - |Fx| [N] on the ground."""
    log_scalar_series(rec, "forces/Fx", t, force[:, 0], name="Fx [N]")
    log_scalar_series(rec, "forces/Fy", t, force[:, 1], name="Fy [N]")
    on_ground = np.array([m is not Mode.FLIGHT for m in modes], dtype=bool)
    margin = p.mu_s * force[:, 1] - np.abs(force[:, 0])
    log_scalar_series(rec, "forces/cone_margin", t[on_ground], margin[on_ground], name="mu_s Fy - |Fx| [N]")


def log_mode(rec: rr.RecordingStream, t: np.ndarray, modes: list[Mode]) -> None:
    """``mode`` as a numeric step series: 0 stance, 1 slide, 2 flight."""
    codes = np.array([MODE_CODES[Mode(m)] for m in modes], dtype=float)
    style = rr.SeriesLines(names="mode (0 stance, 1 slide, 2 flight)", interpolation_mode="StepAfter")
    _static(rec, "mode", style)
    if codes.size:
        _send(rec, "mode", t, rr.Scalars.columns(scalars=codes))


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


def log_events(rec: rr.RecordingStream, events: list[Event]) -> None:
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


def blueprint() -> rrb.Blueprint:
    """Layout: robot 2D view left; states, forces, control/mode series and the event log right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="Robot", origin="/", contents=["+ /robot/**", "+ /world/**"]),
            rrb.Vertical(
                rrb.TimeSeriesView(name="States", origin="/", contents=["+ /states/**", "+ /reference/**"]),
                rrb.TimeSeriesView(name="Ground force", origin="/forces"),
                rrb.TimeSeriesView(name="Torque and mode", origin="/", contents=["+ /control/**", "+ /mode"]),
                rrb.TextLogView(name="Events", origin="/events"),
                row_shares=[3, 3, 2, 2],
            ),
            column_shares=[1, 1],
        ),
        collapse_panels=True,
    )


def write_recording(
    path: PathLike,
    traj: Trajectory,
    p: RobotParameters,
    *,
    application_id: str = "twolink",
    recording_name: str,
) -> Path:
    """Write ``traj`` to a Rerun ``.rrd`` file at ``path`` (no viewer, no network).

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
        rec.send_recording_name(recording_name)

        n = len(traj.t)
        t = np.asarray(traj.t, dtype=float)
        state = np.asarray(traj.state, dtype=float).reshape(n, 8)
        force = np.asarray(traj.force, dtype=float).reshape(n, 2)
        reference = np.asarray(traj.reference, dtype=float).reshape(n, 4)
        modes = [Mode(m) for m in traj.mode]
        r = positions(p, state.T)

        xs = np.concatenate([r.foot[0], r.joint[0], r.tip[0], [0.0]])
        reach = p.l1 + p.l2
        log_display_frame(rec)
        log_ground(rec, float(xs.min()) - reach, float(xs.max()) + reach)
        log_links(rec, t, r)
        log_masses(rec, t, r, p)
        log_com(rec, t, r.com)
        log_com_path(rec, r.com)
        log_contact_force(rec, t, r.foot, force, p)
        log_states(rec, t, state)
        log_reference(rec, t, reference)
        log_control(rec, t, np.asarray(traj.u, dtype=float).reshape(n))
        log_forces(rec, t, force, modes, p)
        log_mode(rec, t, modes)
        log_events(rec, list(traj.events))
        rec.flush()
    finally:
        rec.disconnect()
    return path


__all__ = [
    "TIMELINE",
    "MODE_CODES",
    "write_recording",
    "blueprint",
    "mass_radii",
    "event_text",
    "log_scalar_series",
    "log_display_frame",
    "log_ground",
    "log_links",
    "log_masses",
    "log_com",
    "log_com_path",
    "log_contact_force",
    "log_states",
    "log_reference",
    "log_control",
    "log_forces",
    "log_mode",
    "log_events",
]
