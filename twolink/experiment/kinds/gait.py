"""``kind: gait``: repeated hops, their per-hop table, gait metrics and Poincaré return map (issue 12).

One simulation of the hop controller's gait (``controller.gait``: ``rest`` or ``continuous``,
``hops: K``) from the spec's initial state; every event gets the index of the hop whose cycle
it falls in (``detail.hop``; a cycle runs from the previous landing to the hop's own landing,
events after the last landing of a completed gait have none). Then, with ``return_map``,
the return map P of the landing section (`twolink.control.return_map`): the fixed point by
Newton's method from the gait's last landing, the Jacobian's eigenvalues at two
finite-difference steps, the verdict, and the iterates of P from perturbed starts.

Data files: ``trajectory.parquet``, ``events.json`` (by ``outputs.dataset``) and
``recording.rrd`` (``outputs.recording``), written by the dataset and recording writers the
simulate kind uses, over the whole gait; ``gait.json`` always (the per-hop table, the
take-offs, the gait's landing sections and the return-map analysis). Figures
(`twolink.outputs.gait_figures`): foot x and COM height over the gait with the hops shaded,
the per-hop metrics against the hop index, the return map of the main component. The
report's own sections: `twolink.outputs.gait_report`.

Units: s, m, rad, m/s, rad/s, N m, J.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ...control.holonomy import drift_cancellations, dynamic_phase_bounds, time_of_flight
from ...control.gait import gait_metrics, hop_events, hop_table
from ...control.hop import PREDICTIVE_PHASES
from ...control.return_map import (
    SECTION_COORDINATES,
    SECTION_UNITS,
    CycleFailure,
    LandingReturnMap,
    find_fixed_point,
    iterate_from,
    section_coordinates,
    stability,
    step_sizes,
)
from ...model.dynamics import angular_momentum_com, geometric_phase
from ...model.kinematics import velocities
from ...model.parameters import RobotParameters
from ...model.state import Mode
from ...outputs.gait_report import gait_sections
from ...outputs.report import (
    ReportParts,
    controller_rows,
    format_value,
    robot_rows,
    simulation_rows,
)
from ...sim.trajectory import Trajectory
from ..build import BuildError, build
from ..metrics import COMMON_METRICS, SIMULATION_OUTCOMES, common_metrics
from ..rundir import raise_if_interrupted, read_run_file
from ..spec import ExperimentSpec
from .base import BaseKind, Figures, KindResult, RunContext, normalize

__all__ = ["KIND", "GaitKind", "GaitData", "GAIT_METRICS", "label_hops", "takeoff_records", "drift_windows"]

#: Top-level metrics of a gait run (besides `COMMON_METRICS`).
GAIT_METRICS = frozenset({
    "hops_requested", "hops_completed", "total_advance", "distance", "duration", "average_speed",
    "stride_period", "stride_period_std", "stride_period_range", "advance_mean", "advance_std",
    "advance_range", "work_positive", "work_absolute", "cost_of_transport", "cost_of_transport_absolute",
    "max_landing_error", "min_clearance_foot", "min_clearance_joint",
    "min_clearance_tip", "max_peak_torque",
    "fixed_point_converged", "fixed_point_residual", "spectral_radius", "eigenvalue_difference",
    "return_map_stable", "hop_table", "return_map", "search_runs", "search_max_hops", "search_endings",
})
_NO_DATASET = "deleted, or the run had outputs.dataset: false"
_HIDDEN = frozenset({"hop_table", "return_map"})


class GaitData:
    """A gait run's data as saved: the trajectory (and its dataset table), the event records and ``gait.json``."""

    def __init__(self, trajectory: Trajectory, events: list[dict[str, Any]], gait: dict[str, Any], table: Any = None):
        self.trajectory, self.events, self.gait, self.table = trajectory, events, gait, table


# --------------------------------------------------------------------------- analysis


def label_hops(traj: Trajectory, landings: Sequence[float], hops_requested: int) -> Trajectory:
    """``traj`` with ``detail["hop"] = k`` on every event of hop k's cycle (previous landing < t <= landing).

    Events after the last landing belong to the next hop if the gait went on (it failed
    there), and to none when all ``hops_requested`` hops were completed (the final recovery).
    """
    bounds = list(landings)
    events = []
    for e in traj.events:
        k = next((i + 1 for i, t in enumerate(bounds) if e.t <= t), None)
        if k is None and len(bounds) < hops_requested:
            k = len(bounds) + 1
        events.append(e if k is None else replace(e, detail={**e.detail, "hop": k}))
    return replace(traj, events=events)


def drift_windows(p: RobotParameters, n_max: int, pT_max: float = 10.0) -> list[dict[str, Any]]:
    """Every (n, j) of Eq. 6 with |n| <= n_max and the interval of p_theta1 T [kg m^2] where it is a solution.

    Eq. 6 needs D = n psi_g + 2 pi j inside U = (a, b) p_theta1 T (`dynamic_phase_bounds`, a < b;
    reversed for p_theta1 T < 0), so p_theta1 T must lie in (D / b, D / a) for D > 0 and in
    (D / a, D / b) for D < 0. The pairs are those `drift_cancellations` (the planner's search)
    returns for U = (-b, b) pT_max: the windows that reach within ``pT_max`` of 0 on either side,
    listed by their distance from 0 (the edge nearest 0), smaller |n| first.
    """
    psi = geometric_phase(p)
    a, b = dynamic_phase_bounds(p, 1.0, 1.0)
    out = []
    for c in drift_cancellations(psi, (-b * pT_max, b * pT_max), n_max):
        D = c.dynamic_phase(psi)
        if D == 0.0:  # n = j = 0: never inside the open U
            continue
        lo, hi = (D / b, D / a) if D > 0.0 else (D / a, D / b)
        out.append({"n": c.n, "j": c.j, "dynamic_phase": D, "pT_min": lo, "pT_max": hi})
    return sorted(out, key=lambda w: (min(abs(w["pT_min"]), abs(w["pT_max"])), abs(w["n"]), -w["n"]))


def takeoff_records(traj: Trajectory, p: RobotParameters, plans: Sequence[Any]) -> list[dict[str, Any]]:
    """Every take-off from the ground (completed hops and a failing one): time, p_theta1, T, p_theta1 T, n."""
    out = []
    by_time = {float(pl.t_takeoff): pl for pl in plans}
    for e in traj.events:
        if e.mode_after is not Mode.FLIGHT or e.mode_before not in (Mode.STANCE, Mode.SLIDE):
            continue
        vy = float(velocities(p, e.state).com[1])
        T = time_of_flight(p, vy) if vy > 0 else None
        pt = float(angular_momentum_com(p, e.state))
        plan = by_time.get(float(e.t))
        out.append({"hop": e.detail.get("hop"), "t": float(e.t), "from": e.mode_before.value,
                    "p_theta1": pt, "time_of_flight": T, "p_theta1_T": pt * T if T is not None else None,
                    "n": plan.n if plan is not None else None, "planned": plan is not None})
    return out


def _jsonable_eigs(lam: np.ndarray) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in lam]


def _main_component(V: np.ndarray | None, w: np.ndarray | None, landings: np.ndarray,
                    s: np.ndarray | None = None) -> int:
    """The section coordinate shown in the return-map figure.

    With eigenvectors: the largest entry of the dominant eigenvector (of the largest |w|), each entry
    divided by its coordinate's typical size max(1, |s_i|) (the finite differences' scale, `step_sizes`;
    s the fixed point, else the last landing), so that rad, m/s and rad/s compare. Otherwise the
    coordinate that varies most over the gait's landings, by the same scale.
    """
    if V is not None and w is not None:
        ref = landings[-1] if s is None else s
        v = np.abs(V[:, int(np.argmax(np.abs(w)))]) / np.maximum(1.0, np.abs(ref))
        return int(np.argmax(v))
    if len(landings) >= 2:
        return int(np.argmax(np.ptp(landings, axis=0) / np.maximum(1.0, np.abs(landings).max(axis=0))))
    return 0


def simulate(*args: Any, **kwargs: Any) -> Trajectory:
    """`twolink.sim.hybrid.simulate`, imported at the first call (not by ``twolink validate``)."""
    from ...sim.hybrid import simulate as run

    return run(*args, **kwargs)


def return_map_analysis(spec: ExperimentSpec, setup: Any, landings: np.ndarray, failed: bool) -> dict[str, Any]:
    """The return-map analysis of ``spec.return_map`` from the gait's landing sections (rows: hops).

    ``failed``: the gait ended with a failing hop after its last landing.
    """
    rm = spec.return_map
    gait = spec.controller.gait
    out: dict[str, Any] = {"section": "touchdown of each planned flight, before the impact",
                           "coordinates": list(SECTION_COORDINATES), "units": list(SECTION_UNITS),
                           "mode": gait.mode, "rest_time": gait.rest_time if gait.mode == "rest" else None,
                           "poles": list(spec.controller.poles)}
    if len(landings) == 0:
        out.update(status="no_landing", message="no hop landed: the map has no point of the section to start from")
        return out
    Pm = LandingReturnMap(setup.params, setup.controller, replace(setup.options, t_final=rm.cycle_time))
    # the gait's landings are iterates of P: s_(k+1) = P(s_k). Start from the last landing, unless the
    # gait failed in the cycle after it (P is undefined there): then from the landing nearest a fixed point.
    steps = np.max(np.abs(np.diff(landings, axis=0)), axis=1) if len(landings) >= 2 else np.zeros(0)
    if failed and steps.size:
        k = int(np.argmin(steps))
        s0 = landings[k]
        out["start"] = (f"landing {k + 1} of the gait, the one P moves least (max |s_(k+1) - s_k| = "
                        f"{steps[k]:.3g}): the gait failed in the cycle after its last landing, where P is undefined")
    else:
        s0 = landings[-1]
        out["start"] = f"the gait's last landing (landing {len(landings)})"
    out["gait_steps"] = [float(v) for v in steps]
    jac0 = np.zeros((6, 6)) if rm.initial_jacobian == "zero" else None
    fp = find_fixed_point(Pm, s0, tol=rm.tol, h=rm.newton_step, jac0=jac0, central=False,
                          max_iterations=rm.max_iterations)
    raise_if_interrupted()
    out["fixed_point"] = {"s": [float(v) for v in fp.s], "residual": fp.residual if math.isfinite(fp.residual) else None,
                          "tolerance": fp.tolerance, "converged": fp.converged, "evaluations": fp.evaluations,
                          "iterations": fp.iterations, "method": fp.method, "message": fp.message,
                          "start": [float(v) for v in s0]}
    try:
        P_star = Pm(fp.s)
        out["fixed_point"]["P"] = [float(v) for v in P_star]
    except CycleFailure as failure:
        out["fixed_point"]["P"] = None
        out["fixed_point"]["P_failure"] = str(failure)
    V = w = None
    try:
        st = stability(Pm, fp.s, steps=tuple(rm.fd_steps), central=rm.central)
    except CycleFailure as failure:
        out["stability"] = None
        out["stability_failure"] = (f"the map is undefined within a finite-difference step of the point "
                                    f"({failure.outcome}: {failure.message})")
    else:
        w, V = np.linalg.eig(st.jacobians[1])
        out["stability"] = {
            "at": "fixed point" if fp.converged else "point where the search stopped",
            "steps": list(st.steps), "central": rm.central,
            "step_sizes": [[float(v) for v in step_sizes(fp.s, h)] for h in st.steps],
            "eigenvalues": [_jsonable_eigs(lam) for lam in st.eigenvalues],
            "moduli": [[float(abs(z)) for z in lam] for lam in st.eigenvalues],
            "eigenvalue_difference": st.eigenvalue_difference, "spectral_radius": st.spectral_radius,
            "stable": st.stable, "verdict": st.verdict,
        }
    raise_if_interrupted()
    comp = _main_component(V, w, landings, fp.s)
    out["main_component"] = comp
    starts = []
    if fp.converged and V is not None and rm.perturbed_starts > 0:
        k = int(np.argmax(np.abs(w)))
        dominant = np.real(V[:, k])
        rng = np.random.default_rng(12)
        directions = [("dominant eigenvector", dominant)]
        directions += [(f"random direction {i}", rng.normal(size=6)) for i in range(1, rm.perturbed_starts)]
        for label, d in directions[:rm.perturbed_starts]:
            start = fp.s + rm.perturbation * d / np.max(np.abs(d))
            conv = iterate_from(Pm, fp.s, start, rm.perturbed_hops)
            raise_if_interrupted()
            starts.append({"direction": label, "start": [float(v) for v in conv.start],
                           "iterates": [[float(v) for v in it] for it in conv.iterates],
                           "errors": [float(v) for v in conv.errors], "ratios": [float(v) for v in conv.ratios],
                           "mean_rate": conv.mean_rate, "outcome": conv.outcome})
    out["perturbed_starts"] = starts
    out["evaluations"] = Pm.evaluations
    out["status"] = "analysed"
    return out


def gait_search(spec: ExperimentSpec, ctx: RunContext) -> list[dict[str, Any]]:
    """The spec's gait run at every (amplitude, rejoin phase) of ``spec.gait_search``, without outputs.

    Each row: the amplitude [rad], the rejoin phase, the outcome and its reason, the hops completed,
    and p_theta1 T [kg m^2] at every take-off (the quantity Eq. 6 needs inside a window).
    """
    c = spec.controller
    rows = []
    progress = ctx.progress
    for a in spec.gait_search.amplitudes:
        for r in spec.gait_search.rejoin:
            variant = spec.model_copy(update={"controller": c.model_copy(update={
                "orbit": c.orbit.model_copy(update={"amplitude": a}),
                "gait": c.gait.model_copy(update={"rejoin": r})})})
            row: dict[str, Any] = {"amplitude": a, "rejoin": r}
            try:
                setup = build(variant)
            except BuildError as err:
                rows.append({**row, "outcome": "build_error", "reason": err.key, "hops_completed": 0,
                             "p_theta1_T": [], "message": err.message})
                continue
            if progress is not None and progress.enabled:
                progress.restart(f"search a = {a:g}, rejoin {format_value(r)}", spec.simulation.t_final)
            try:
                traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options,
                                progress=progress if progress is not None and progress.enabled else None)
            finally:
                if progress is not None:
                    progress.close()
            raise_if_interrupted()
            done = len(setup.controller.landings)
            tos = takeoff_records(traj, setup.params, setup.controller.plans)
            rows.append({**row, "outcome": traj.outcome, "reason": traj.reason or None, "hops_completed": done,
                         "p_theta1_T": [t["p_theta1_T"] for t in tos], "message": traj.message})
    return rows


def _max_or_none(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return max(vals) if vals else None


def _min_or_none(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return min(vals) if vals else None


# --------------------------------------------------------------------------- the kind


class GaitKind(BaseKind):
    """Repeated hops of the hop controller and their Poincaré analysis."""

    name = "gait"
    shows_progress = True
    outcomes = SIMULATION_OUTCOMES

    def check(self, spec: ExperimentSpec) -> None:
        g = spec.controller.gait if spec.controller.type == "hop" else None
        if (g is not None and g.mode == "continuous" and g.rejoin == "predictive" and spec.return_map is not None
                and spec.return_map.enabled):
            raise BuildError("return_map", "not available with controller.gait.rejoin: predictive (its phase is "
                             "chosen at each landing toward the run's first landing, which a cycle started at a "
                             "section state does not know); set return_map.enabled: false or a fixed rejoin")
        build(spec)

    def metric_names(self, controller: str) -> frozenset[str]:
        return COMMON_METRICS | GAIT_METRICS

    def run_label(self, controller: str) -> str:
        return "gait run"

    def run(self, spec: ExperimentSpec, dest: Path, ctx: RunContext) -> KindResult:
        import pyarrow.parquet as pq

        from ...outputs.dataset import events_records, trajectory_from_table, trajectory_table, write_json

        setup = build(spec)
        ctrl, p = setup.controller, setup.params
        K = spec.controller.gait.hops
        progress = ctx.progress
        try:
            shown = progress if progress is not None and progress.enabled else None
            traj = simulate(p, ctrl, setup.initial_state, setup.options, progress=shown)
        finally:
            if progress is not None:
                progress.close()
        raise_if_interrupted()
        breaks = ctrl.law_changes
        hops = hop_table(traj, p, breaks)
        gm = gait_metrics(traj, p, hops, breaks)
        traj = label_hops(traj, [h.t_landing for h in hops], K)
        landing_rows = [int(np.nonzero(traj.t == land.t)[0][0]) for _, land in hop_events(traj)][:len(hops)]
        landings = np.zeros((0, 6))
        if landing_rows:  # the first landing's angles wrapped to [-pi, pi), the others within pi of them
            first = section_coordinates(traj.state[landing_rows[0]])
            landings = np.array([section_coordinates(traj.state[i], near=first) for i in landing_rows])
        takeoffs = takeoff_records(traj, p, ctrl.plans)

        outcome = traj.outcome
        if outcome == "completed" and len(hops) < K:
            outcome = "in_flight" if traj.mode[-1] is Mode.FLIGHT else "stood"
        message = traj.message
        if outcome == "completed":
            message = f"{len(hops)} of {K} hops completed; {traj.message}"

        metrics = common_metrics(traj, p)
        g = gm.as_dict()
        g.pop("outcome"), g.pop("message")
        metrics.update(hops_requested=K, **g)
        metrics["max_landing_error"] = _max_or_none(
            [max(h.landing_error_theta1, h.landing_error_theta2) for h in hops])
        for part in ("foot", "joint", "tip"):  # lowest over the flights of the gait
            metrics[f"min_clearance_{part}"] = _min_or_none([getattr(h, f"min_clearance_{part}") for h in hops])
        metrics["max_peak_torque"] = _max_or_none([h.peak_torque for h in hops])
        metrics["hop_table"] = [h.as_dict() for h in hops]

        analysis = None
        if spec.return_map is not None and spec.return_map.enabled:
            analysis = return_map_analysis(spec, setup, landings, failed=len(hops) < K)
            st = analysis.get("stability") or {}
            fp = analysis.get("fixed_point") or {}
            metrics.update(fixed_point_converged=fp.get("converged"), fixed_point_residual=fp.get("residual"),
                           spectral_radius=st.get("spectral_radius"),
                           eigenvalue_difference=st.get("eigenvalue_difference"),
                           return_map_stable=st.get("stable") if fp.get("converged") else None)
            metrics["return_map"] = {k: analysis.get(k) for k in ("status", "main_component", "evaluations")}

        search = gait_search(spec, ctx) if spec.gait_search is not None else None
        if search is not None:
            metrics["search_runs"] = len(search)
            metrics["search_max_hops"] = max(r["hops_completed"] for r in search)
            counts: dict[str, int] = {}
            for r in search:
                counts[r["reason"] or r["outcome"]] = counts.get(r["reason"] or r["outcome"], 0) + 1
            metrics["search_endings"] = dict(sorted(counts.items()))
        gait_record = normalize({
            "mode": spec.controller.gait.mode, "hops_requested": K, "hops": [h.as_dict() for h in hops],
            "law_changes": list(breaks), "takeoffs": takeoffs,
            "landings": landings.tolist(), "landing_times": [h.t_landing for h in hops],
            "drift_windows": drift_windows(p, spec.controller.flight.n_max),
            "rejoin_phases": list(ctrl.rejoin_phases), "return_map": analysis,
            "outcome": outcome, "message": message, "search": search,
        })
        write_json(dest / "gait.json", gait_record)
        records = normalize(events_records(traj))
        table = trajectory_table(traj, p)
        if spec.outputs.dataset:
            pq.write_table(table, str(dest / "trajectory.parquet"))
            write_json(dest / "events.json", records)
        if spec.outputs.recording:
            from ...outputs.recording import write_recording

            write_recording(dest / "recording.rrd", traj, p, recording_name=spec.name)
        saved = GaitData(trajectory_from_table(table, records), records, gait_record, table)
        return KindResult(outcome, message, metrics, p.as_dict(), data=saved, events=records)

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> GaitData:
        from ...outputs.dataset import (check_event_records, check_trajectory_table, read_json, read_trajectory,
                                        trajectory_from_table)

        events = read_run_file(run_dir, "events.json", lambda f: check_event_records(read_json(f)), _NO_DATASET)
        table = read_run_file(run_dir, "trajectory.parquet", lambda f: check_trajectory_table(read_trajectory(f)),
                              _NO_DATASET)
        gait = read_run_file(run_dir, "gait.json", read_json, "deleted")
        return GaitData(trajectory_from_table(table, events), events, gait, table)

    def figures(self, dest: Path, data: GaitData, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        from ...outputs.gait_figures import gait_motion_figure, per_hop_figure, return_map_figure
        from ...outputs.figures import save_figure

        g = data.gait
        figures: Figures = []
        fig = gait_motion_figure(data.trajectory, p, g["hops"], title=f"{g['mode']} gait: foot and centre of mass")
        save_figure(fig, dest / "gait_motion.png")
        figures.append(("Foot x and centre-of-mass height over the whole gait; each hop's flight shaded and "
                        "numbered, its cycle (previous landing to landing) bounded by dotted lines", "gait_motion.png"))
        if g["hops"]:
            fig = per_hop_figure(g["hops"], title="Per-hop metrics")
            save_figure(fig, dest / "per_hop.png")
            figures.append(("Per-hop advance, cycle time, flight time, landing error (log scale), joint work and "
                            "peak torque against the hop index", "per_hop.png"))
        if g.get("search"):
            from ...outputs.gait_figures import search_figure

            fig = search_figure(g["search"], title="Search: hops completed")
            save_figure(fig, dest / "search.png")
            figures.append(("Hops completed by the gait at each rejoin phase and orbit amplitude searched "
                            "(how each run ended: gait.json, key search)", "search.png"))
        rm = g.get("return_map")
        if rm and rm.get("status") == "analysed":
            fig = return_map_figure(g["landings"], rm, title="Return map at the landing section")
            save_figure(fig, dest / "return_map.png")
            c = rm["main_component"]
            figures.append((f"Return map of the main component {SECTION_COORDINATES[c]} "
                            f"[{SECTION_UNITS[c]}]: s_(k+1) against s_k for the gait's landings and the "
                            "perturbed starts, the fixed point and the identity line", "return_map.png"))
        return figures

    def report_events(self, data: GaitData) -> Sequence[Mapping[str, Any]]:
        return data.events

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        c = spec_dict.get("controller") or {}
        gs = c.get("gait") or {}
        how = (f"rest {format_value(gs.get('rest_time'))} s at the equilibrium between hops" if gs.get("mode") == "rest"
               else f"rejoin the orbit at the landing, at the phase (of {PREDICTIVE_PHASES} tried) whose predicted next "
                    "landing is nearest the first landing" if gs.get("rejoin") == "predictive"
               else f"rejoin the orbit at the landing (phase {format_value(gs.get('rejoin'))})")
        rows = [*controller_rows(summary, spec_dict), ("gait", f"{gs.get('mode')}, {gs.get('hops')} hops; {how}"),
                *robot_rows(summary, spec_dict), *simulation_rows(spec_dict)]
        rms = spec_dict.get("return_map")
        if rms and rms.get("enabled"):
            rows.append(("return map", f"Newton to {format_value(rms['tol'])} from the last landing "
                                       f"({rms['initial_jacobian']} starting Jacobian), FD steps "
                                       f"{format_value(rms['fd_steps'])} ({'central' if rms['central'] else 'forward'}), "
                                       f"{rms['perturbed_starts']} perturbed starts of "
                                       f"{format_value(rms['perturbation'])} × {rms['perturbed_hops']} hops"))
        sections = gait_sections(summary.get("metrics") or {}, data.gait if data is not None else {}, gs)
        return ReportParts(run_rows=rows, sections=sections, hidden_metrics=_HIDDEN)

    def key_metrics(self, summary: Mapping[str, Any]) -> Sequence[str]:
        return ["hops_completed", "average_speed", "stride_period", "cost_of_transport", "spectral_radius"]


KIND = GaitKind()
