"""Figures of a hopping gait: its motion with the hops shaded, per-hop metrics, the return map.

Pure functions of the data handed in (a `Trajectory`, the per-hop table as records, the
return-map analysis as saved in ``gait.json``); each returns a new matplotlib `Figure`
built without pyplot. `twolink.outputs.figures.save_figure` writes the PNG.

* `gait_motion_figure` - foot x and centre-of-mass height [m] over the whole gait, each hop's
  flight shaded and numbered, the cycle boundaries (landings) dotted;
* `per_hop_figure` - advance, cycle and flight time, landing error, joint work and peak torque
  against the hop index;
* `return_map_figure` - s_{k+1} against s_k of the main section coordinate for the gait's
  landings and the perturbed starts, with the fixed point and the identity line;
* `search_figure` - hops completed over the (rejoin phase, amplitude) grid of a gait search.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..model.kinematics import positions
from ..model.parameters import RobotParameters
from ..sim.trajectory import Trajectory

__all__ = ["gait_motion_figure", "per_hop_figure", "return_map_figure", "search_figure"]

_FLIGHT = {"facecolor": "#8ecae6", "alpha": 0.45}


def _figure(figsize: tuple[float, float]) -> Figure:
    return Figure(figsize=figsize, layout="constrained")


def gait_motion_figure(
    traj: Trajectory, p: RobotParameters, hops: Sequence[Mapping[str, Any]], *, title: str | None = None,
) -> Figure:
    """Foot x [m] and centre-of-mass height [m] against t [s]; flights shaded and numbered by hop."""
    fig = _figure((9.0, 5.2))
    ax_x, ax_y = fig.subplots(2, 1, sharex=True)
    com = positions(p, traj.state.T).com
    ax_x.plot(traj.t, traj.state[:, 0], color="#1d3557", linewidth=1.3, label="foot x")
    ax_y.plot(traj.t, com[1], color="#e63946", linewidth=1.3, label="COM height")
    for h in hops:
        for ax in (ax_x, ax_y):
            ax.axvspan(h["t_takeoff"], h["t_landing"], **_FLIGHT)
            ax.axvline(h["t_landing"], color="0.4", linestyle=":", linewidth=0.9)
        ax_y.annotate(str(h["index"]), xy=(0.5 * (h["t_takeoff"] + h["t_landing"]), 1.0),
                      xycoords=("data", "axes fraction"), ha="center", va="bottom", fontsize="small")
    ax_x.set_ylabel("foot x [m]")
    ax_y.set_ylabel("COM height [m]")
    ax_y.set_xlabel("t [s]")
    for ax in (ax_x, ax_y):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(float(traj.t[0]), float(traj.t[-1]))
    if title:
        fig.suptitle(title)
    return fig


#: (key(s), label, log scale) of each per-hop panel.
_PANELS = (
    (("advance",), "advance [m]", False),
    (("cycle_time", "flight_time"), "time [s]", False),
    (("landing_error_theta1", "landing_error_theta2"), "landing error [rad]", True),
    (("work_positive", "work_absolute"), "joint work [J]", False),
    (("peak_torque", "peak_torque_flight"), "peak |u| [N m]", False),
    (("min_clearance_joint", "min_clearance_tip"), "min clearance [m]", False),
)


def per_hop_figure(hops: Sequence[Mapping[str, Any]], *, title: str | None = None) -> Figure:
    """Per-hop metrics against the hop index (one panel per quantity, see `_PANELS`)."""
    fig = _figure((9.0, 5.6))
    axes = fig.subplots(2, 3, sharex=True).ravel()
    k = np.array([h["index"] for h in hops])
    for ax, (keys, label, log) in zip(axes, _PANELS):
        for key in keys:
            y = np.array([np.nan if h.get(key) is None else h[key] for h in hops], dtype=float)
            if log:
                y = np.maximum(y, 1e-16)  # an exact landing (error 0) drawn at the bottom
            ax.plot(k, y, marker="o", markersize=4, linewidth=1.0, label=key)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if len(keys) > 1:
            ax.legend(fontsize="x-small")
    for ax in axes[3:]:
        ax.set_xlabel("hop index")
    if k.size:
        axes[0].set_xticks(k if k.size <= 12 else np.unique(np.linspace(k[0], k[-1], 12).round().astype(int)))
    if title:
        fig.suptitle(title)
    return fig


def _return_map_panel(ax, L: np.ndarray, analysis: Mapping[str, Any], c: int,
                      window: tuple[float, float] | None, legend: bool) -> None:
    """One panel of `return_map_figure`; ``window``: the (lo, hi) shown on both axes (None: everything)."""
    points = [L[:, c]]
    if len(L) >= 2:
        ax.plot(L[:-1, c], L[1:, c], marker="o", linestyle="-", color="#1d3557", linewidth=0.8,
                label="gait landings (s_k, s_k+1)")
    for s in analysis.get("perturbed_starts") or []:
        it = np.asarray(s["iterates"], dtype=float)
        points.append(it[:, c])
        if len(it) >= 2:
            ax.plot(it[:-1, c], it[1:, c], marker="s", markersize=4, linestyle="--", linewidth=0.8,
                    label=f"perturbed start: {s['direction']}")
    fp = analysis["fixed_point"]
    s_star = np.asarray(fp["s"], dtype=float)
    P_s = fp.get("P")
    points.append([s_star[c]])
    if P_s is not None:
        points.append([P_s[c]])
        label = "fixed point s*" if fp["converged"] else "search stopped at (s, P(s))"
        ax.plot([s_star[c]], [P_s[c]], marker="*", markersize=14, color="#e63946", linestyle="none", label=label)
    if window is None:
        allv = np.concatenate([np.asarray(v, dtype=float).ravel() for v in points])
        lo, hi = float(np.min(allv)), float(np.max(allv))
        pad = max(0.08 * (hi - lo), 1e-9 * max(1.0, abs(hi)), 1e-12)
        lo, hi = lo - pad, hi + pad
    else:
        lo, hi = window
    ax.plot([lo, hi], [lo, hi], color="0.5", linewidth=0.9, label="identity s_k+1 = s_k")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.grid(True, alpha=0.3)
    ax.ticklabel_format(useOffset=False)
    if legend:
        ax.legend(fontsize="x-small")


def return_map_figure(
    landings: Sequence[Sequence[float]], analysis: Mapping[str, Any], *, title: str | None = None,
) -> Figure:
    """s_{k+1} against s_k of the main coordinate: the gait's landings, the perturbed starts, s* and the identity.

    Left: everything; right (with perturbed starts): a window around s* as wide as they reach,
    where the iterates close in on the fixed point.
    """
    c = int(analysis["main_component"])
    name, unit = analysis["coordinates"][c], analysis["units"][c]
    L = np.asarray(landings, dtype=float).reshape(-1, 6)
    s_c = float(analysis["fixed_point"]["s"][c])
    near = [np.asarray(s["iterates"], dtype=float)[:, c] for s in analysis.get("perturbed_starts") or []]
    if not near:  # no perturbed starts (no fixed point): one panel with everything
        fig = _figure((6.4, 5.6))
        axes = [fig.subplots()]
        _return_map_panel(axes[0], L, analysis, c, None, legend=True)
    else:
        spread = max(float(np.max(np.abs(v - s_c))) for v in near)
        half = 1.3 * max(spread, 1e-6 * max(1.0, abs(s_c)))
        fig = _figure((11.0, 5.4))
        axes = list(fig.subplots(1, 2))
        _return_map_panel(axes[0], L, analysis, c, None, legend=True)
        _return_map_panel(axes[1], L, analysis, c, (s_c - half, s_c + half), legend=False)
        axes[0].set_title("all iterates", fontsize="medium")
        axes[1].set_title(f"near the fixed point (± {half:.3g} {unit})", fontsize="medium")
    for ax in axes:
        ax.set_xlabel(f"{name}_k [{unit}]")
        ax.set_ylabel(f"{name}_k+1 [{unit}]")
    if title:
        fig.suptitle(title)
    return fig


def search_figure(rows: Sequence[Mapping[str, Any]], *, title: str | None = None) -> Figure:
    """Hops completed at each (rejoin phase, orbit amplitude) of a gait search, as a grid of cells.

    x: the rejoin phases in the order searched (``nearest`` first when searched), y: the amplitudes
    [rad]; the colour and the number in a cell are the hops completed by that run.
    """
    from matplotlib import colormaps
    from matplotlib.colors import BoundaryNorm

    phases: list[Any] = []
    for r in rows:
        if r["rejoin"] not in phases:
            phases.append(r["rejoin"])
    amps = sorted({float(r["amplitude"]) for r in rows})
    grid = np.full((len(amps), len(phases)), np.nan)
    for r in rows:
        grid[amps.index(float(r["amplitude"])), phases.index(r["rejoin"])] = r["hops_completed"]
    top = int(np.nanmax(grid)) if np.isfinite(grid).any() else 0
    cmap = colormaps["viridis"].resampled(top + 1)
    norm = BoundaryNorm(np.arange(-0.5, top + 1.5), cmap.N)
    fig = _figure((11.0, 1.6 + 0.32 * len(amps)))
    ax = fig.subplots()
    mesh = ax.pcolormesh(np.arange(len(phases) + 1) - 0.5, np.arange(len(amps) + 1) - 0.5, grid, cmap=cmap,
                         norm=norm, edgecolors="white", linewidth=0.4)
    if grid.size <= 1500:
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(j, i, f"{int(v)}", ha="center", va="center", fontsize=6,
                        color="white" if v < 0.6 * max(top, 1) else "black")
    labels = ["nearest" if ph == "nearest" else f"{float(ph):.3g}" for ph in phases]
    step = max(1, len(phases) // 16)
    ax.set_xticks(np.arange(len(phases))[::step], labels[::step], rotation=45, ha="right", fontsize="small")
    ax.set_yticks(np.arange(len(amps)), [f"{a:g}" for a in amps], fontsize="small")
    ax.set_xlabel("rejoin phase [rad]")
    ax.set_ylabel("orbit amplitude [rad]")
    cbar = fig.colorbar(mesh, ax=ax, ticks=range(top + 1), fraction=0.03)
    cbar.set_label("hops completed")
    if title:
        fig.suptitle(title)
    return fig
