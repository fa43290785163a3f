"""Gait analysis of repeated hops: the per-hop table and the gait metrics (Section 3.2).

Pure functions of a simulated `Trajectory` (no files, no spec). A *hop* is a take-off from
the ground (a change into flight from stance or slide) and the first touchdown after it; its
*cycle* runs from the previous hop's landing (the start of the run for the first hop) to its
own landing, so the cycles tile the run up to the last landing and the advances add up to
the foot's displacement. Rebounds after a touchdown (the foot thrown off again at once) are
part of the cycle that follows, not hops.

Units: s, m, rad, N m, J. The joint work is W = int u dtheta2/dt dt (u is the generalized
force on theta2, so u dtheta2/dt is the joint's mechanical power); W+ integrates its positive
part only (work the actuator does on the robot), |W| its absolute value. The cost of
transport is W+ / (m g |d|) (and |W| / (m g |d|)) with m the total mass and d the foot's
advance (signed: a gait may move backward, and its cost is as positive as forward).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from ..model.contact import flight_dynamics
from ..model.kinematics import accelerations, heights, velocities
from ..model.parameters import RobotParameters
from ..model.state import Mode
from ..sim.trajectory import Event, Trajectory
from .hop import HOPS_COMPLETED
from .stance import wrap_angle

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Hop:
    """One row of the per-hop table (times in s, lengths in m, angles in rad, torque N m, work J)."""

    index: int  #: 1 for the first hop
    t_cycle_start: float  #: previous landing (run start for the first hop)
    t_takeoff: float
    t_landing: float
    flight_time: float
    cycle_time: float  #: t_landing - t_cycle_start
    n: int  #: leg turns: theta2 changed by -2 pi n in flight (rounded)
    j: int  #: theta1 changed by 2 pi j in flight (rounded)
    x_takeoff: float
    x_landing: float
    advance: float  #: foot x at this landing minus at the cycle start
    landing_error_theta1: float  #: |theta1(landing) - theta1(take-off)| mod 2 pi
    landing_error_theta2: float
    min_clearance_foot: float  #: lowest interior minimum of the foot height in flight (inf if none)
    min_clearance_joint: float  #: lowest joint height in flight
    min_clearance_tip: float
    peak_torque: float  #: max |u| over the cycle (at the samples and just after a law change)
    peak_torque_flight: float  #: max |u| in flight
    work_positive: float  #: int max(u dtheta2, 0) over the cycle
    work_absolute: float  #: int |u dtheta2| over the cycle
    work_net: float  #: int u dtheta2 over the cycle

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class GaitMetrics:
    """Metrics of a gait over its steady cycles (from the first landing to the last).

    The first cycle starts from the initial state (standing, or a landing of the return map)
    and is excluded from the averages; with fewer than two hops they are None.
    """

    hops_completed: int
    outcome: str
    message: str
    total_advance: float  #: sum of the per-hop advances = x(last landing) - x(start) [m]
    distance: float | None  #: x(last landing) - x(first landing) [m]
    duration: float | None  #: t(last landing) - t(first landing) [s]
    average_speed: float | None  #: distance / duration [m/s]
    stride_period: float | None  #: mean cycle time of hops 2.. [s]
    stride_period_std: float | None  #: standard deviation of those cycle times [s]
    stride_period_range: float | None  #: max - min of those cycle times [s]
    advance_mean: float | None  #: mean advance of hops 2.. [m]
    advance_std: float | None
    advance_range: float | None
    work_positive: float | None  #: W+ over the steady cycles [J]
    work_absolute: float | None  #: |W| over the steady cycles [J]
    cost_of_transport: float | None  #: W+ / (m g |distance|)
    cost_of_transport_absolute: float | None  #: |W| / (m g |distance|)

    def as_dict(self) -> dict:
        return asdict(self)


def _row(traj: Trajectory, t: float, after: bool) -> int:
    """Index of the row at event time t: its far side (``after``) or near side."""
    idx = np.nonzero(traj.t == t)[0]
    return int(idx[-1] if after else idx[0])


def joint_power(traj: Trajectory) -> np.ndarray:
    """u dtheta2/dt at every row [W] (NaN torques, rows the controller could not evaluate, count 0)."""
    return np.nan_to_num(traj.u * traj.state[:, 7])


def _extrapolated(t: np.ndarray, f: np.ndarray, a: float, b: float) -> float:
    """int_a^b of the polynomial (degree <= 3) through the samples (t, f)."""
    deg = min(3, t.size - 1)
    ref = t[-1]
    c = np.polynomial.Polynomial.fit(t - ref, f, deg).convert().integ() if deg > 0 else None
    if c is None:
        return float(f[0] * (b - a))
    return float(c(b - ref) - c(a - ref))


def _piece(t: np.ndarray, f: np.ndarray, t0: float, t1: float) -> float:
    """int_{t0}^{t1} f dt from samples inside [t0, t1] of a smooth f: Simpson between them, the
    cubic through the four samples nearest each end extrapolated over the gaps to t0 and t1."""
    if t.size == 0:
        return 0.0
    from scipy.integrate import simpson  # here, not at the top: `build` imports this module

    total = float(simpson(f, x=t)) if t.size >= 3 else float(np.sum(0.5 * np.diff(t) * (f[:-1] + f[1:])))
    if t1 > t[-1]:
        total += _extrapolated(t[-4:], f[-4:], t[-1], t1)
    if t0 < t[0]:
        total += _extrapolated(t[:4], f[:4], t0, t[0])
    return total


def segment_integral(t: np.ndarray, f: np.ndarray, breaks: Sequence[float] = ()) -> float:
    """int f dt over sampled rows of a trajectory, smooth piece by smooth piece.

    Rows on either side of an event share its time and the integrand may jump there, so each
    run of strictly increasing times is integrated on its own, and split further at
    ``breaks``, times [s] where the controller changed its law between events (the end of a
    rest, `HopController.law_changes`). Within a piece Simpson's rule; over the gap from the
    last sample before a break (or the piece's end) the cubic through the samples before it,
    extrapolated. The last row of a run is not used, only its time: at a touchdown the
    controller's flight law has already run past its plan's end for a few 1e-11 s when the
    event is located, so the torque recorded there is not the left limit of the torque
    integrated up to it.
    """
    cuts = np.nonzero(np.diff(t) <= 0.0)[0] + 1
    total = 0.0
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, t.size]):
        if b - a < 2:
            continue
        ts, fs, end = t[a:b - 1], f[a:b - 1], float(t[b - 1])
        inner = sorted(x for x in breaks if ts[0] < x < end)
        for lo, hi in zip([float(ts[0])] + inner, inner + [end]):
            keep = (ts >= lo) & (ts < hi) if lo == ts[0] else (ts > lo) & (ts < hi)
            total += _piece(ts[keep], fs[keep], lo, hi)
    return total


def work_between(traj: Trajectory, i0: int, i1: int, breaks: Sequence[float] = ()) -> tuple[float, float, float]:
    """(W+, |W|, W) [J] of the joint from row i0 to row i1 (`segment_integral` of u dtheta2/dt).

    The error is O(dt^4) for the smooth net power and O(dt^2) at the kinks of its positive
    part and absolute value (about 0.1 % of W+ and |W| at 200 Hz for the paper's hop).
    """
    t = traj.t[i0:i1 + 1]
    P = joint_power(traj)[i0:i1 + 1]
    return (segment_integral(t, np.maximum(P, 0.0), breaks), segment_integral(t, np.abs(P), breaks),
            segment_integral(t, P, breaks))


def _hermite(h0: float, h1: float, d0: float, d1: float, a0: float, a1: float, dt: float) -> np.ndarray:
    """Power-basis coefficients in s = (t - t0) / dt of the Hermite interpolant on one interval:
    the quintic through (h, h', h'') at both ends, or the cubic through (h, h') where an end's
    h'' is not finite."""
    d0, d1 = d0 * dt, d1 * dt
    if not (math.isfinite(a0) and math.isfinite(a1)):
        return np.array([h0, d0, 3.0 * (h1 - h0) - 2.0 * d0 - d1, 2.0 * (h0 - h1) + d0 + d1])
    c2 = 0.5 * a0 * dt * dt
    r0, r1, r2 = h1 - h0 - d0 - c2, d1 - d0 - 2.0 * c2, a1 * dt * dt - 2.0 * c2
    return np.array([h0, d0, c2, 10.0 * r0 - 4.0 * r1 + 0.5 * r2, -15.0 * r0 + 7.0 * r1 - r2,
                     6.0 * r0 - 3.0 * r1 + 0.5 * r2])


def lowest(t: np.ndarray, h: np.ndarray, dh: np.ndarray, ddh: np.ndarray | None = None,
           interior: bool = False) -> float:
    """Lowest value of a height h(t) [m] known exactly at samples, with its rate dh (and acceleration ddh).

    A local minimum lies where the rate changes sign from - to +. Each sample interval where the
    exact sampled rate does so (dh[i] < 0 <= dh[i+1]) holds one; it is located as the lowest
    critical point there of the Hermite interpolant of the exact end values: the quintic through
    (h, dh, ddh), error O(dt^6), or the cubic through (h, dh), O(dt^4), where ddh is not given or
    not finite at an end. The sign changes come from the exact rates, not from the interpolant: at
    a take-off from rest (h = dh = 0 at the first sample, then h ~ t^3) a cubic through the end
    values can dip below zero in the first interval, where the height itself only rises. A minimum
    and a maximum within one sample interval of each other are not resolved.

    ``interior``: only these minima count, not the end points (a foot's near-touches between
    take-off and landing); inf when there is none. Otherwise the end values count too.
    """
    keep = np.r_[True, np.diff(t) > 0.0]
    t, h, dh = t[keep], h[keep], dh[keep]
    dd = np.full(t.shape, np.nan) if ddh is None else np.asarray(ddh, dtype=float)[keep]
    vals = [] if interior or t.size == 0 else [float(h[0]), float(h[-1])]
    last = t.size - 2
    for i in np.nonzero((dh[:-1] < 0.0) & (dh[1:] >= 0.0))[0]:
        c = _hermite(h[i], h[i + 1], dh[i], dh[i + 1], dd[i], dd[i + 1], t[i + 1] - t[i])
        poly = np.polynomial.Polynomial(c)
        # the interpolant falls at s = 0 and does not at s = 1, so its lowest value on [0, 1] is at a
        # critical point in (0, 1]; any other point of [0, 1] evaluated is no lower
        s = np.r_[np.clip(poly.deriv().roots().real, 0.0, 1.0), 1.0]
        if interior and i == last:  # the last sample itself is an end point
            s = s[s < 1.0]
        if s.size:
            vals.append(float(poly(s).min()))
    return min(vals) if vals else math.inf


def flight_clearances(
    p: RobotParameters, t: np.ndarray, states: np.ndarray, u: np.ndarray
) -> tuple[float, float, float]:
    """Lowest heights [m] of foot, joint and tip over a flight from its rows (times, states, torques).

    Foot: its interior minima only (it starts and ends on the ground; inf when it has none); joint
    and tip: their lowest values, end points included. `lowest` on the exact heights, vertical
    velocities and accelerations at the rows (kinematics of the state, the flight dynamics with the
    row's torque; a row without a torque, NaN, has no acceleration).
    """
    yf, yj, yt = heights(p, states.T)
    v = velocities(p, states.T)
    ddq = np.array([flight_dynamics(p, s, uk)[0][4:] if math.isfinite(uk) else np.full(4, np.nan)
                    for s, uk in zip(states, u)]).reshape(-1, 4)
    a = accelerations(p, states.T, ddq.T)
    return (lowest(t, yf, v.foot[1], a.foot[1], interior=True), lowest(t, yj, v.joint[1], a.joint[1]),
            lowest(t, yt, v.tip[1], a.tip[1]))


def hop_events(traj: Trajectory) -> list[tuple[Event, Event]]:
    """(take-off, landing) event pairs of the completed hops, in order.

    A take-off is a change into flight from stance or slide; its landing the first touchdown
    after it. A hop whose touchdown ended the run with a failure (an early touchdown) is not
    completed; one that ended it with ``hops_completed`` is.
    """
    pairs = []
    events = traj.events
    for i, e in enumerate(events):
        if e.mode_after is not Mode.FLIGHT or e.mode_before in (None, Mode.FLIGHT):
            continue
        landing = next((f for f in events[i + 1:] if f.kind == "touchdown"), None)
        if landing is None:
            break
        ended = landing.detail.get("ended")
        if ended is not None and ended != HOPS_COMPLETED:
            break
        pairs.append((e, landing))
    return pairs


def hop_table(traj: Trajectory, p: RobotParameters, breaks: Sequence[float] = ()) -> list[Hop]:
    """The per-hop table of a run (see the module docstring for the definitions).

    ``breaks``: times [s] where the controller changed its law between events
    (`HopController.law_changes`), so that the joint work is integrated piece by piece.
    """
    hops: list[Hop] = []
    x = traj.state[:, 0]
    t_prev, i_prev = float(traj.t[0]), 0
    for k, (to, land) in enumerate(hop_events(traj), start=1):
        i_to = _row(traj, to.t, after=True)
        i_land = _row(traj, land.t, after=False)  # the pre-impact row
        s_to, s_land = traj.state[i_to], traj.state[i_land]
        fl = traj.state[i_to:i_land + 1]
        tf = traj.t[i_to:i_land + 1]
        clear_foot, clear_joint, clear_tip = flight_clearances(p, tf, fl, traj.u[i_to:i_land + 1])
        i_start = _row(traj, t_prev, after=True)
        u_cycle = np.abs(traj.u[i_start:i_land + 1])
        peak = float(np.nanmax(u_cycle))
        for tb in breaks:  # a law change between samples: the torque just after it, extrapolated
            after = np.nonzero((traj.t > tb) & (np.arange(traj.t.size) <= i_land))[0][:4]
            if t_prev < tb < land.t and after.size == 4 and np.all(np.diff(traj.t[after]) > 0):
                fit = np.polynomial.Polynomial.fit(traj.t[after] - tb, traj.u[after], 3).convert()
                peak = max(peak, abs(float(fit(0.0))))
        w_pos, w_abs, w_net = work_between(traj, i_prev, i_land, breaks)
        d1, d2 = s_land[2] - s_to[2], s_land[3] - s_to[3]
        hops.append(Hop(
            index=k, t_cycle_start=t_prev, t_takeoff=float(to.t), t_landing=float(land.t),
            flight_time=float(land.t - to.t), cycle_time=float(land.t - t_prev),
            n=int(round(-d2 / TWO_PI)), j=int(round(d1 / TWO_PI)),
            x_takeoff=float(s_to[0]), x_landing=float(s_land[0]),
            advance=float(s_land[0] - x[i_prev]),
            landing_error_theta1=float(abs(wrap_angle(d1))),
            landing_error_theta2=float(abs(wrap_angle(d2))),
            min_clearance_foot=clear_foot, min_clearance_joint=clear_joint, min_clearance_tip=clear_tip,
            peak_torque=peak,
            peak_torque_flight=float(np.nanmax(np.abs(traj.u[i_to:i_land + 1]))),
            work_positive=w_pos, work_absolute=w_abs, work_net=w_net,
        ))
        t_prev, i_prev = float(land.t), i_land
    return hops


def _stats(values: list[float]) -> tuple[float | None, float | None, float | None]:
    if not values:
        return None, None, None
    a = np.asarray(values)
    return float(a.mean()), float(a.std()), float(a.max() - a.min())


def gait_metrics(
    traj: Trajectory, p: RobotParameters, hops: list[Hop] | None = None, breaks: Sequence[float] = (),
) -> GaitMetrics:
    """Gait metrics of a run (speed, stride period, cost of transport, hop-to-hop variation).

    Averages run over the steady cycles, from the first landing to the last (hops 2..K);
    the work and the distance of the cost of transport over the same window.
    """
    hops = hop_table(traj, p, breaks) if hops is None else hops
    total = float(sum(h.advance for h in hops))
    none = dict.fromkeys(("distance", "duration", "average_speed", "stride_period", "stride_period_std",
                          "stride_period_range", "advance_mean", "advance_std", "advance_range",
                          "work_positive", "work_absolute", "cost_of_transport",
                          "cost_of_transport_absolute"))
    base = dict(hops_completed=len(hops), outcome=traj.outcome, message=traj.message, total_advance=total)
    if len(hops) < 2:
        return GaitMetrics(**base, **none)
    steady = hops[1:]
    distance = float(hops[-1].x_landing - hops[0].x_landing)
    duration = float(hops[-1].t_landing - hops[0].t_landing)
    w_pos = float(sum(h.work_positive for h in steady))
    w_abs = float(sum(h.work_absolute for h in steady))
    weight_distance = p.total_mass * p.g * abs(distance)
    period = _stats([h.cycle_time for h in steady])
    adv = _stats([h.advance for h in steady])
    return GaitMetrics(
        **base, distance=distance, duration=duration, average_speed=distance / duration,
        stride_period=period[0], stride_period_std=period[1], stride_period_range=period[2],
        advance_mean=adv[0], advance_std=adv[1], advance_range=adv[2],
        work_positive=w_pos, work_absolute=w_abs,
        cost_of_transport=w_pos / weight_distance if distance != 0.0 else None,
        cost_of_transport_absolute=w_abs / weight_distance if distance != 0.0 else None,
    )
