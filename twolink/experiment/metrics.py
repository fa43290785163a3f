"""Summary metrics of a run, computed from the trajectory (and the controller's own records).

Units: m, s, rad, m/s, J. Angles compared "mod 2 pi" use the wrapped difference in [-pi, pi).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..control.flight import FlightPlan
from ..control.gait import flight_clearances
from ..control.hop import HopController
from ..control.stance import wrap_angle
from ..control.zero_dynamics import Equilibrium
from ..model.dynamics import angular_momentum_com, energy
from ..model.kinematics import heights
from ..model.parameters import RobotParameters
from ..model.state import Mode
from ..sim.trajectory import Trajectory

from .registry import known_metrics, known_outcomes  # noqa: F401 - kept here for callers of the old names

if TYPE_CHECKING:  # only for annotations: the spec sits below this module
    from .spec import ExperimentSpec


class BuiltRun(Protocol):
    """What `simulate_metrics` needs of a built run (`twolink.experiment.build.Setup` has it)."""

    params: RobotParameters
    controller: Any
    equilibrium: Equilibrium | None
    orbit: Any


#: Kinds of events the simulator reports (see twolink.sim.events).
EVENT_KINDS = ("start", "cone_exit", "slip_stop", "liftoff", "touchdown", "zeno", "fell", "controller_singular")

#: Distance from the equilibrium (max of wrapped angle errors [rad]) below which a hop has recovered.
RECOVERED_TOL = 0.05
#: Largest landing-configuration error (each angle, mod 2 pi) [rad] of a hop that landed as planned.
LANDING_TOL = 1e-3


def _f(x: Any) -> float | None:
    x = float(x)
    return None if math.isnan(x) else x


def grazing_resolved(traj: Trajectory) -> int:
    """Phases that began with a guard exactly at zero that left it away from its crossing (the foot
    leaving the ground tangentially after an impact, a slip starting from rest) and crossed it again
    within the first step: the events that end them carry detail ``grazing`` (`twolink.sim.events`).
    solve_ivp's event rule fires each such guard at the phase's start, where the same transition is
    taken again at the same instant (in hop-map: until the run ended ``chattering``)."""
    return sum(1 for e in traj.events if "grazing" in e.detail)


def zeno_resolved(traj: Trajectory) -> int:
    """Accumulations of impacts (a foot bouncing with restitution > 0, its flights shrinking
    geometrically toward a time) that the simulator continued from their limit on the ground:
    its ``zeno`` events (`twolink.sim.zeno`). 0 for the paper's inelastic impact, which never bounces."""
    return sum(1 for e in traj.events if e.kind == "zeno")


def common_metrics(traj: Trajectory, p: RobotParameters) -> dict[str, Any]:
    """Facts of any run: duration, event counts, time per mode, travel, energy, clearances."""
    s = traj.state
    _, yj, yt = heights(p, s.T)
    counts = dict.fromkeys(EVENT_KINDS, 0)  # every kind, so "no liftoff" is a count of 0
    for e in traj.events:
        counts[e.kind] = counts.get(e.kind, 0) + 1
    return {
        "sim_outcome": traj.outcome,
        "message": traj.message,
        "reason": traj.reason or None,
        "t_end": _f(traj.t[-1]),
        "event_counts": counts,
        "time_in_mode": {m.value: traj.time_in_mode(m) for m in Mode},
        "x_initial": _f(s[0, 0]),
        "x_final": _f(s[-1, 0]),
        "max_foot_height": _f(s[:, 1].max()),
        "min_joint_height": _f(yj.min()),
        "min_tip_height": _f(yt.min()),
        "energy_initial": _f(energy(p, s[0])),
        "energy_final": _f(energy(p, s[-1])),
        "left_ground": bool(any(m is Mode.FLIGHT for m in traj.mode)),
        "grazing_resolved": grazing_resolved(traj),
        "zeno_resolved": zeno_resolved(traj),
    }


def tracking_metrics(traj: Trajectory, settle: float) -> dict[str, Any]:
    """Max and RMS tracking error of theta1, theta2 against the reference after ``settle`` seconds
    (theta - theta_ref: the regulator's own error, its reference being on the branch it acts on)."""
    ref = traj.reference
    mask = (traj.t >= settle) & ~np.isnan(ref[:, 0]) & np.array([m is not Mode.FLIGHT for m in traj.mode])
    out: dict[str, Any] = {"tracking_window_start": settle}
    for i, name in ((0, "theta1"), (1, "theta2")):
        e = traj.state[mask, 2 + i] - ref[mask, i] if mask.any() else np.array([np.nan])
        out[f"max_tracking_error_{name}"] = _f(np.max(np.abs(e)))
        out[f"rms_tracking_error_{name}"] = _f(np.sqrt(np.mean(np.square(e))))
    return out


def slide_metrics(traj: Trajectory, period: float) -> dict[str, Any]:
    """Slide direction(s), distance per orbit period and average speed of the foot."""
    starts = [e for e in traj.events if e.mode_after is Mode.SLIDE and e.mode_before is not Mode.SLIDE]
    # every entry into a slide, including a reversal straight from sliding the other way
    directions = sorted({int(e.detail["direction"]) for e in traj.events
                         if e.mode_after is Mode.SLIDE and e.detail.get("direction")})
    x = traj.state[:, 0]
    duration = float(traj.t[-1] - traj.t[0])
    if len(starts) >= 2:
        # from the first slide start to the last: whole cycles only
        x0, x1 = (x[_row(traj, e.t, after=True)] for e in (starts[0], starts[-1]))
        per_cycle = (x1 - x0) / (len(starts) - 1)
    else:
        per_cycle = float("nan")
    return {
        "slide_count": len(starts),
        "slide_directions": directions,
        "slide_direction": ("+x" if directions == [1] else "-x" if directions == [-1] else
                            "both" if directions else "none"),
        "distance_per_cycle": _f(per_cycle),
        "slide_interval": _f(np.median(np.diff([e.t for e in starts]))) if len(starts) >= 2 else None,
        "average_speed": _f((x[-1] - x[0]) / duration) if duration > 0 else None,
        "orbit_period": period,
    }


def _row(traj: Trajectory, t: float, after: bool) -> int:
    """Index of the row at event time t, on its far side (``after``) or near side."""
    idx = np.nonzero(traj.t == t)[0]
    return int(idx[-1] if after else idx[0])


def hop_metrics(
    traj: Trajectory, p: RobotParameters, controller: HopController, eq: Equilibrium
) -> dict[str, Any]:
    """Take-off, plan, flight, landing and recovery facts of the hop experiment (Section 3.2)."""
    started = [t for t, _ in controller.excitations if t <= traj.t[-1]]  # (a rest's end is listed when scheduled)
    out: dict[str, Any] = {"hops": len(controller.plans), "landings": len(controller.landings),
                           "excitation_start": _f(started[0]) if started else None}
    # a take-off leaves the ground: the start of a run in the air (mode_before None) is none
    takeoffs = [e for e in traj.events
                if e.mode_after is Mode.FLIGHT and e.mode_before in (Mode.STANCE, Mode.SLIDE)]
    if not takeoffs:
        out["outcome"] = "slid" if traj.outcome == "completed" and any(
            e.mode_after is Mode.SLIDE for e in traj.events) else (
            "stood" if traj.outcome == "completed" else traj.outcome)
        return out
    to = takeoffs[0]
    s_to = to.state
    out.update({
        "takeoff_time": _f(to.t),
        "takeoff_state": [float(v) for v in s_to],
        "takeoff_from": to.mode_before.value if to.mode_before else None,
        "takeoff_L_com": _f(angular_momentum_com(p, s_to)),
    })
    if controller.plans:
        plan: FlightPlan = controller.plans[0]
        out["plan"] = plan.as_dict()
        out.update({"n": plan.n, "leg_rotation": plan.leg_rotation, "planned_time_of_flight": plan.T,
                    "planned_delta_theta1": plan.delta_theta1})
    landing = next((e for e in traj.events if e.kind == "touchdown" and e.t > to.t), None)
    i0 = _row(traj, to.t, after=True)
    i1 = _row(traj, landing.t, after=False) if landing else len(traj.t) - 1
    fl = traj.state[i0:i1 + 1]
    if fl.size:
        foot, joint, tip = flight_clearances(p, traj.t[i0:i1 + 1], fl, traj.u[i0:i1 + 1])
        L = angular_momentum_com(p, fl.T)
        out.update({
            "min_clearance_foot": _f(foot),
            "min_clearance_joint": _f(joint),
            "min_clearance_tip": _f(tip),
            "L_com_drift": _f(np.max(np.abs(L - L[0]))),
            "max_torque_flight": _f(np.max(np.abs(traj.u[i0:i1 + 1]))),
        })
    if landing is None:
        out["outcome"] = traj.outcome if traj.outcome != "completed" else "in_flight"
        return out
    s_land = traj.state[i1]
    later = [e for e in traj.events if e.t >= landing.t and e.mode_after is Mode.FLIGHT]
    post = traj.t >= landing.t
    post_modes = [m for m, keep in zip(traj.mode, post) if keep]
    post_t = traj.t[post]
    out["bounces_after_landing"] = len(later)
    out["flight_time_after_landing"] = float(sum(
        b - a for a, b, m in zip(post_t[:-1], post_t[1:], post_modes[:-1]) if m is Mode.FLIGHT))
    d1, d2 = s_land[2] - s_to[2], s_land[3] - s_to[3]
    out.update({
        "landing_time": _f(landing.t),
        "time_of_flight": _f(landing.t - to.t),
        "delta_theta1": _f(d1),
        "delta_theta2": _f(d2),
        "landing_error_theta1": _f(abs(wrap_angle(d1))),
        "landing_error_theta2": _f(abs(wrap_angle(d2))),
        "landing_mode": landing.mode_after.value if landing.mode_after else None,
        "landing_impulse": landing.detail.get("impulse"),
        "advance": _f(traj.state[-1, 0] - traj.state[0, 0]),
    })
    final = traj.state[-1]
    err = np.r_[wrap_angle(final[2:4] - [eq.theta1, eq.theta2]), final[6:8]]
    out["final_distance_from_equilibrium"] = _f(np.max(np.abs(err[:2])))
    out["final_rate_norm"] = _f(np.linalg.norm(err[2:]))
    landed_as_planned = max(out["landing_error_theta1"], out["landing_error_theta2"]) < LANDING_TOL
    if traj.outcome != "completed":
        out["outcome"] = traj.outcome
    elif len(controller.plans) > 1:
        out["outcome"] = "hopped_repeatedly"
    elif not landed_as_planned:
        out["outcome"] = "landed_off_configuration"
    elif out["final_distance_from_equilibrium"] < RECOVERED_TOL:
        out["outcome"] = "hopped"
    else:
        out["outcome"] = "landed_not_recovered"
    return out


def _head(traj: Trajectory, end: int) -> Trajectory:
    """The first ``end`` rows of ``traj`` (and the events up to the last kept time)."""
    t_last = traj.t[end - 1] if end else -math.inf
    return replace(
        traj, t=traj.t[:end], state=traj.state[:end], mode=traj.mode[:end], u=traj.u[:end],
        force=traj.force[:end], reference=traj.reference[:end],
        events=[e for e in traj.events if e.t <= t_last],
    )


def _slide_starts(traj: Trajectory) -> list[float]:
    return [float(e.t) for e in traj.events if e.mode_after is Mode.SLIDE and e.mode_before is not Mode.SLIDE]


def simulate_metrics(spec: ExperimentSpec, setup: BuiltRun, traj: Trajectory) -> tuple[dict[str, Any], str]:
    """Metrics and outcome of a simulated run of ``spec`` (built as ``setup``).

    regulator: common + tracking (after min(2 s, t_final / 2)) + slide metrics; outcome
    ``slid`` when it slid, never left the ground and completed. hop: common + hop metrics (their outcome) + tracking before take-off, the slides
    before take-off and the tracking error at take-off. zero/constant: common metrics. With a
    torque limit, the share of simulated time at the limit (``torque_saturated_fraction``).
    """
    p = setup.params
    metrics = common_metrics(traj, p)
    metrics["energy_change"] = (
        None if metrics["energy_initial"] is None or metrics["energy_final"] is None
        else metrics["energy_final"] - metrics["energy_initial"]
    )
    outcome = traj.outcome
    ctype = spec.controller.type
    limit = getattr(spec.controller, "torque_limit", None)
    if limit is not None:
        saturated = np.abs(np.nan_to_num(traj.u[:-1])) >= limit * (1 - 1e-12)
        span = float(traj.t[-1] - traj.t[0])
        metrics["torque_saturated_fraction"] = (
            float(np.sum(np.diff(traj.t)[saturated]) / span) if span > 0 else None
        )  # share of the simulated time, independent of the sample rate
    if ctype == "regulator":
        metrics.update(tracking_metrics(traj, min(2.0, spec.simulation.t_final / 2.0)))
        metrics.update(slide_metrics(traj, setup.orbit.period))
        if traj.outcome == "completed" and metrics["slide_count"] > 0 and not metrics["left_ground"]:
            outcome = "slid"
    elif ctype == "hop":
        hop = hop_metrics(traj, p, setup.controller, setup.equilibrium)
        outcome = hop.pop("outcome")
        metrics.update(hop)
        takeoff = metrics.get("takeoff_time")
        # up to the take-off from the ground (a run that starts in the air flies before it); ground rows only
        if takeoff is not None:
            end = _row(traj, takeoff, after=True)
        elif setup.controller.plans:  # its one take-off was the start in the air: nothing was excited before it
            end = 0
        else:
            end = len(traj.t)
        if end > 0:
            t_pre = float(traj.t[end - 1])
            metrics.update(tracking_metrics(_head(traj, end), min(2.0, t_pre / 2.0)))
            metrics["tracking_window_end"] = t_pre
        if takeoff is not None:
            metrics["slides_before_takeoff"] = sum(1 for t in _slide_starts(traj) if t < takeoff)
            # on the ground-side row at the take-off; a take-off at a law change (a rest's end) has none,
            # and the row before it belongs to the law that was replaced
            if end > 0 and traj.t[end - 1] == takeoff:
                ref = traj.reference[end - 1, :2]
                err = traj.state[end - 1, 2:4] - ref
                metrics["takeoff_tracking_error"] = (
                    float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else None
                )
            else:
                metrics["takeoff_tracking_error"] = None
    return metrics, outcome


# --------------------------------------------------------------------------- names

#: Metric names (top level of summary.json's metrics) of every simulated run.
COMMON_METRICS = frozenset({
    "sim_outcome", "message", "reason", "t_end", "event_counts", "time_in_mode", "x_initial",
    "x_final", "max_foot_height", "min_joint_height", "min_tip_height", "energy_initial",
    "energy_final", "energy_change", "left_ground", "torque_saturated_fraction", "grazing_resolved",
    "zeno_resolved",
})
TRACKING_METRICS = frozenset({
    "tracking_window_start", "tracking_window_end", "max_tracking_error_theta1",
    "rms_tracking_error_theta1", "max_tracking_error_theta2", "rms_tracking_error_theta2",
})
SLIDE_METRICS = frozenset({
    "slide_count", "slide_directions", "slide_direction", "distance_per_cycle", "slide_interval",
    "average_speed", "orbit_period",
})
HOP_METRICS = frozenset({
    "hops", "landings", "takeoff_time", "takeoff_state", "takeoff_from", "takeoff_L_com", "plan", "n",
    "leg_rotation", "planned_time_of_flight", "planned_delta_theta1", "min_clearance_foot",
    "min_clearance_joint", "min_clearance_tip", "L_com_drift", "max_torque_flight", "landing_time",
    "time_of_flight", "delta_theta1", "delta_theta2", "landing_error_theta1", "landing_error_theta2",
    "landing_mode", "landing_impulse", "advance", "bounces_after_landing", "flight_time_after_landing",
    "final_distance_from_equilibrium", "final_rate_norm", "slides_before_takeoff", "takeoff_tracking_error",
    "excitation_start",
})
ORBIT_FORCE_METRICS = frozenset({
    "orbits", "cone_exit_amplitude", "negative_fy_amplitude", "largest_valid_amplitude",
    "scan_min", "scan_max", "scan_steps", "scan_valid",
})
SWEEP_METRICS = frozenset({"parameter", "n_points", "point_columns", "outcome_counts", "values_by_outcome", "points"})

#: Outcomes a run of each kind can end with (the summary's top-level ``outcome``).
SIMULATION_OUTCOMES = frozenset({
    "completed", "fell", "chattering", "controller_singular", "no_drift_cancellation",
    "integration_failed", "budget_exceeded", "slid", "stood", "in_flight", "hopped", "hopped_repeatedly",
    "landed_off_configuration", "landed_not_recovered", "thrown_off", "hops_completed",
})


#: Keys below the top level of the metrics that hold a mapping (for ``expect: metric: a.b``).
PLAN_FIELDS = frozenset({
    "effort", "t_takeoff", "time_of_flight", "t_landing", "p_theta1", "geometric_phase",
    "geometric_phase_quadrature", "U", "n", "j", "leg_rotation", "delta_theta1", "coefficients",
    "predicted_clearance", "predicted_max_torque",
})


#: Outcomes a point of a sweep can have: its run's, or ``build_error`` (the point cannot be built).
SWEEP_POINT_OUTCOMES = SIMULATION_OUTCOMES | {"build_error"}
#: Outcomes a point of a map can have: also ``invalid`` (the point's spec does not validate).
MAP_POINT_OUTCOMES = SWEEP_POINT_OUTCOMES | {"invalid"}


def known_subkeys(root: str, kind: str | None = None) -> frozenset[str] | None:
    """Keys of the mapping metric ``root`` of a run of ``kind`` (None when ``root`` is not a known mapping).

    ``outcome_counts`` has one key per outcome a point can have: `MAP_POINT_OUTCOMES` for a
    map, else `SWEEP_POINT_OUTCOMES`.
    """
    return {
        "event_counts": frozenset(EVENT_KINDS),
        "time_in_mode": frozenset(m.value for m in Mode),
        "outcome_counts": MAP_POINT_OUTCOMES if kind == "map" else SWEEP_POINT_OUTCOMES,
        "plan": PLAN_FIELDS,
    }.get(root)
