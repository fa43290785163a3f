"""Figures of a simulated run, mirroring the paper's Figures 4-8.

Every function is pure: it takes a `Trajectory` (or arrays) and `RobotParameters` and
returns a new `matplotlib.figure.Figure` built without pyplot, so nothing here touches a
global figure state or needs a display. `save_figure` writes the PNG, drawing the figure once;
`MarginLayout` places the panels so that their labels fit.

* `configuration_figure` - theta1, theta2 and foot x versus t with the controller reference
  dashed (Figures 5 and 7; ``wrap=True`` shows the angles mod 2 pi as in Figure 7);
* `frames_figure` - the robot drawn every 0.08 s (Figures 6 and 8; `frame_times` says when);
* `forces_figure` - Fy against Fx with the static friction cone (Figure 4);
* `forces_time_figure` - Fx, Fy, friction-cone margin and torque versus t;
* `sweep_figure` - outcome and a metric across a parameter sweep.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.image import imsave
from matplotlib.layout_engine import LayoutEngine
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..model.kinematics import positions
from ..model.parameters import RobotParameters
from ..model.state import THETA1, THETA2, X, Mode
from ..sim.trajectory import Trajectory

TWO_PI = 2.0 * np.pi
#: Largest value drawn for a wrapped angle (keeps wrapped data inside [0, 2 pi)).
_WRAP_TOP = np.nextafter(TWO_PI, 0.0)

#: Background shading per contact mode (stance is left unshaded).
MODE_STYLE: dict[Mode, dict] = {
    Mode.STANCE: {"facecolor": "none", "edgecolor": "0.6", "label": "stance (foot pinned)"},
    Mode.SLIDE: {"facecolor": "#f4a261", "alpha": 0.30, "label": "slide"},
    Mode.FLIGHT: {"facecolor": "#8ecae6", "alpha": 0.45, "label": "flight"},
}
#: Vertical markers at these events.
EVENT_STYLE: dict[str, dict] = {
    "liftoff": {"color": "#9b2226", "linestyle": (0, (5, 2, 1, 2)), "linewidth": 1.2},
    "touchdown": {"color": "#2a6f2b", "linestyle": (0, (1, 1.5)), "linewidth": 1.5},
}
DPI = 120
#: zlib level of the PNGs: 1 writes them about twice as fast as PIL's default 6, ~10 % larger.
PNG_COMPRESS_LEVEL = 1
#: Frame colours: viridis without its pale yellow end, which vanishes on white.
_FRAME_CMAP = ListedColormap(colormaps["viridis"](np.linspace(0.0, 0.85, 256)), name="viridis_dark")


# --------------------------------------------------------------------------- helpers


def _mode_spans(traj: Trajectory) -> list[tuple[float, float, Mode]]:
    """Maximal time intervals ``(t0, t1, mode)`` of constant contact mode.

    Sample ``i``'s mode holds on ``[t[i], t[i+1]]``; zero-length intervals (the duplicate
    samples either side of an event) are skipped.
    """
    spans: list[tuple[float, float, Mode]] = []
    t = np.asarray(traj.t, dtype=float)
    for i in range(len(t) - 1):
        if t[i + 1] <= t[i]:
            continue
        m = traj.mode[i]
        if spans and spans[-1][2] is m and spans[-1][1] >= t[i]:
            spans[-1] = (spans[-1][0], float(t[i + 1]), m)
        else:
            spans.append((float(t[i]), float(t[i + 1]), m))
    return spans


def _shade_modes(ax, traj: Trajectory) -> dict[Mode, Patch]:
    """Shade the background of ``ax`` per contact mode; return a legend patch per mode present."""
    present: dict[Mode, Patch] = {}
    for t0, t1, m in _mode_spans(traj):
        style = dict(MODE_STYLE[m])
        label = style.pop("label")
        if m is not Mode.STANCE:
            ax.axvspan(t0, t1, linewidth=0, zorder=0, **style)
        present.setdefault(m, Patch(label=label, linewidth=0.8, **style))
    return {m: present[m] for m in Mode if m in present}


def _mark_events(ax, traj: Trajectory) -> dict[str, Line2D]:
    """Vertical lines at liftoff/touchdown events; return a legend handle per kind present."""
    handles: dict[str, Line2D] = {}
    for e in traj.events:
        style = EVENT_STYLE.get(e.kind)
        if style is None:
            continue
        ax.axvline(e.t, zorder=1, **style)
        handles.setdefault(e.kind, Line2D([], [], label=e.kind, **style))
    return {k: handles[k] for k in EVENT_STYLE if k in handles}


def _wrap(t: np.ndarray, angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``angle`` mod 2 pi in [0, 2 pi) with the line broken at every wrap.

    Where consecutive samples lie in different 2 pi windings the curve is carried to the
    window edge (linear interpolation of the crossing time), a NaN is inserted so no vertical
    line is drawn, and it resumes from the opposite edge. Two samples at the same time (the
    two sides of an event, where a reference may jump) are only separated by a NaN: carrying
    such a jump to the edge would draw a vertical segment from 0 or 2 pi. Returns new
    ``(t, wrapped)`` arrays.
    """
    t = np.asarray(t, dtype=float)
    a = np.asarray(angle, dtype=float)
    wrapped = np.mod(a, TWO_PI)
    if len(a) < 2:
        return t.copy(), wrapped
    k = np.floor(a / TWO_PI)
    with np.errstate(invalid="ignore"):
        jumps = np.flatnonzero(np.diff(k) != 0)
    jumps = [i for i in jumps if np.isfinite(k[i]) and np.isfinite(k[i + 1])]
    if not jumps:
        return t.copy(), wrapped
    ts: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    start = 0
    for i in jumps:
        ts.append(t[start : i + 1])
        ys.append(wrapped[start : i + 1])
        up = k[i + 1] > k[i]
        if abs(k[i + 1] - k[i]) == 1 and a[i + 1] != a[i] and t[i + 1] > t[i]:
            edge = (k[i + 1] if up else k[i]) * TWO_PI
            tc = t[i] + (edge - a[i]) / (a[i + 1] - a[i]) * (t[i + 1] - t[i])
            ts.append(np.array([tc, tc, tc]))
            ys.append(np.array([_WRAP_TOP, np.nan, 0.0]) if up else np.array([0.0, np.nan, _WRAP_TOP]))
        else:
            ts.append(np.array([0.5 * (t[i] + t[i + 1])]))
            ys.append(np.array([np.nan]))
        start = i + 1
    ts.append(t[start:])
    ys.append(wrapped[start:])
    return np.concatenate(ts), np.concatenate(ys)


def _break_at_jumps(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` with a NaN between two samples at the same time whose values differ (a
    reference that switches at an event), so the switch is not drawn as a vertical line."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    with np.errstate(invalid="ignore"):
        jumps = np.flatnonzero((np.diff(t) == 0) & (np.abs(np.diff(y)) > 0))
    if not jumps.size:
        return t, y
    return np.insert(t, jumps + 1, t[jumps]), np.insert(y, jumps + 1, np.nan)


def _landing_time(traj: Trajectory) -> float | None:
    """Time of the first touchdown that follows a liftoff (else the first touchdown)."""
    lifted = False
    first_td = None
    for e in traj.events:
        if e.kind == "liftoff":
            lifted = True
        elif e.kind == "touchdown":
            if lifted:
                return float(e.t)
            if first_td is None:
                first_td = float(e.t)
    return first_td


def _angle_ticks(ax) -> None:
    ticks = np.arange(5) * np.pi / 2
    ax.set_yticks(ticks, ["0", r"$\pi/2$", r"$\pi$", r"$3\pi/2$", r"$2\pi$"])
    ax.set_ylim(-0.15, TWO_PI + 0.15)


def _time_legend(fig: Figure, handles: Sequence) -> None:
    """One legend for a stack of time series, below the panels (clear of any suptitle)."""
    if handles:
        fig.legend(
            handles=list(handles),
            loc="outside lower center",
            ncols=min(len(handles), 4),
            fontsize="small",
            frameon=False,
        )


class MarginLayout(LayoutEngine):
    """Lay out a figure's grid of axes so that the decorations at its edges fit.

    The margins are measured on the figure's renderer: left, the y axes' tick labels and
    labels; right, those of a colorbar and the overhang of the last x tick label; bottom,
    the lowest x axis and a figure legend at the bottom; top, the axes titles and the
    suptitle; between rows, whatever sticks out of the inner axes. Unlike constrained
    layout, which measures every artist of every axes twice per draw (a third of the time
    to save a run's figures), it looks only at these few artists, and measures again only
    when the new margins changed the ticks.

    Parameters
    ----------
    pad : float
        Space [in] between the decorations and the figure edge.
    gap : float
        Space [in] between the rows of axes, beyond what sticks out of them.
    """

    _adjust_compatible = True
    _colorbar_gridspec = True

    def __init__(self, *, pad: float = 0.06, gap: float = 0.12, **kwargs) -> None:
        super().__init__(**kwargs)
        self._pad, self._gap = pad, gap

    def execute(self, fig: Figure) -> None:
        """Set ``fig``'s subplot parameters from its measured decorations (called by each draw)."""
        axes = [ax for ax in fig.axes if ax.get_subplotspec() is not None and ax.get_visible()]
        if not axes:
            return
        renderer = fig._get_renderer()

        def ticks() -> list[tuple[float, ...]]:
            return [(*ax.xaxis.get_majorticklocs(), np.nan, *ax.yaxis.get_majorticklocs()) for ax in axes]

        for _ in range(2):
            left, right, bottom, top, hspace = self._margins(fig, axes, renderer)
            before = ticks()
            fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top, hspace=hspace)
            if all(np.array_equal(a, b, equal_nan=True) for a, b in zip(before, ticks())):
                break  # the new size kept the ticks, so the labels measured are those drawn

    def _margins(self, fig: Figure, axes: list, renderer) -> tuple[float, float, float, float, float]:
        """(left, right, bottom, top, hspace) as `Figure.subplots_adjust` takes them."""
        width, height = fig.bbox.width, fig.bbox.height
        pad, gap, tol = self._pad * fig.dpi, self._gap * fig.dpi, 1.0  # px
        cells = [ax.get_position(original=True).transformed(fig.transFigure) for ax in axes]
        x0, x1 = min(c.x0 for c in cells), max(c.x1 for c in cells)
        y0, y1 = min(c.y0 for c in cells), max(c.y1 for c in cells)
        over = {"left": [0.0], "right": [0.0], "bottom": [0.0], "top": [0.0], "inner": [0.0]}
        for ax, cell in zip(axes, cells):
            ax.apply_aspect()
            # Only what can stick out at an edge is measured: every y axis (the panels are one
            # column, or an axes and its colorbar), the x axis of the lowest row, the titles of the top row.
            boxes = [ax.yaxis.get_tightbbox(renderer)]
            if cell.y0 <= y0 + tol:
                boxes.append(ax.xaxis.get_tightbbox(renderer))
            if cell.y1 >= y1 - tol:
                boxes += [t.get_window_extent(renderer) for t in (ax.title, ax._left_title, ax._right_title)
                          if t.get_visible() and t.get_text()]
            boxes = [b for b in boxes if b is not None and b.width + b.height > 0]
            if not boxes:
                continue
            deco = type(cell).union(boxes)
            if cell.x0 <= x0 + tol:
                over["left"].append(cell.x0 - deco.x0)
            if cell.x1 >= x1 - tol:
                over["right"].append(deco.x1 - cell.x1)
            if cell.y0 <= y0 + tol:
                over["bottom"].append(cell.y0 - deco.y0)
            if cell.y1 >= y1 - tol:
                over["top"].append(deco.y1 - cell.y1)
            else:
                over["inner"].append(deco.y1 - cell.y1)
        left, right = max(over["left"]) + pad, max(over["right"]) + pad
        bottom, top = max(over["bottom"]) + pad, max(over["top"]) + pad
        for legend in fig.legends:  # figure legends sit at the bottom (see _time_legend, forces_figure)
            bottom += legend.get_window_extent(renderer).height + pad
        if fig._suptitle is not None and fig._suptitle.get_text():
            top += height - fig._suptitle.get_window_extent(renderer).y0
        rows = axes[0].get_subplotspec().get_gridspec().nrows
        space = gap + max(over["inner"])
        cell_height = max((height - top - bottom - (rows - 1) * space) / rows, 1.0)
        clip = lambda v: float(min(max(v, 0.0), 0.45))  # noqa: E731 - keep room for the axes
        return (clip(left / width), 1.0 - clip(right / width), clip(bottom / height), 1.0 - clip(top / height),
                space / cell_height if rows > 1 else fig.subplotpars.hspace)


def _new_figure(figsize: tuple[float, float], layout: str | LayoutEngine | None = None) -> Figure:
    """A figure at the PNG's DPI on an Agg canvas (where `MarginLayout` measures), without pyplot.

    ``layout`` None is a `MarginLayout`; the Figure 4 and sweep figures, drawn once per
    experiment rather than once per run, keep constrained layout.
    """
    fig = Figure(figsize=figsize, dpi=DPI, layout=MarginLayout() if layout is None else layout)
    FigureCanvasAgg(fig)
    return fig


# --------------------------------------------------------------------------- figures


def configuration_figure(
    traj: Trajectory,
    *,
    wrap: bool = False,
    title: str | None = None,
    reference_label: str = "desired orbit",
    reference_after: str | None = None,
    orbit_from: float | None = None,
) -> Figure:
    """theta1, theta2 [rad] and foot x [m] versus t [s] (the paper's Figures 5 and 7).

    The simulated values are solid; the controller reference ``traj.reference[:, 0:2]`` is
    dashed wherever it is defined, broken where it switches at an event (take-off, landing). With ``wrap=True`` the angles (and their reference) are
    drawn mod 2 pi in [0, 2 pi), broken at each wrap (Figure 7). The background is shaded per
    contact mode and liftoff/touchdown events are marked.

    ``reference_after``: when given, the reference after the landing (first touchdown after a
    liftoff) is drawn in another colour with this legend label, e.g. ``"equilibrium"``; the
    paper's Figure 7 shows the orbit before take-off and the equilibrium after landing.
    ``orbit_from`` [s]: with ``reference_after``, the reference before this time (the rest of a
    run that starts with a drop, before its first excitation) is drawn as the one after landing.
    With ``reference_after`` the hop controller's references in flight, theta2's only, are drawn
    apart too: "flight plan" (the planned theta2_d after a take-off) and "joint held (drop)".
    """
    fig = _new_figure((7.5, 7.0))
    axes = fig.subplots(3, 1, sharex=True)
    t = np.asarray(traj.t, dtype=float)
    ref = np.asarray(traj.reference, dtype=float)
    t_split = _landing_time(traj) if reference_after is not None else None

    mode_handles: dict[Mode, Patch] = {}
    event_handles: dict[str, Line2D] = {}
    line_handles: dict[str, Line2D] = {}
    names = [r"$\theta_1$ [rad]", r"$\theta_2$ [rad]", r"foot $x$ [m]"]
    for row, (ax, col, name) in enumerate(zip(axes, (THETA1, THETA2, X), names)):
        mode_handles.update(_shade_modes(ax, traj))
        event_handles.update(_mark_events(ax, traj))
        y = traj.state[:, col]
        if wrap and row < 2:
            tt, yy = _wrap(t, y)
        else:
            tt, yy = t, y
        (h,) = ax.plot(tt, yy, color="k", linewidth=1.5, label="simulated", zorder=3)
        line_handles.setdefault("simulated", h)
        if row < 2:
            r = ref[:, row]
            parts = [(reference_label, np.ones(len(t), bool), "C0")]
            if t_split is not None:
                after = (t >= t_split) | (t < (orbit_from if orbit_from is not None else -np.inf))
                # in flight the hop controller gives theta2's reference only: the plan after a take-off
                # from the ground, the held joint of a drop before it (a bounce keeps the stance law's)
                flight = np.array([m is Mode.FLIGHT for m in traj.mode]) & np.isnan(ref[:, 0])
                lifted = t >= min((e.t for e in traj.events if e.kind == "liftoff"), default=np.inf)
                parts = [(reference_label, ~after & ~flight, "C0"), (reference_after, after & ~flight, "C3"),
                         ("flight plan", flight & lifted, "C2"), ("joint held (drop)", flight & ~lifted, "C7")]
            for label, mask, colour in parts:
                rr = np.where(mask, r, np.nan)
                if not np.isfinite(rr).any():
                    continue
                tr_, rr_ = _break_at_jumps(*(_wrap(t, rr) if wrap else (t, rr)))
                (hr,) = ax.plot(tr_, rr_, color=colour, linestyle="--", linewidth=1.4, label=label, zorder=4)
                line_handles.setdefault(label, hr)
            if wrap:
                _angle_ticks(ax)
        ax.set_ylabel(name)
        ax.grid(True, linewidth=0.4, alpha=0.5)
    axes[-1].set_xlabel("t [s]")
    if len(t):
        axes[-1].set_xlim(t[0], t[-1])
    _time_legend(fig, [*line_handles.values(), *mode_handles.values(), *event_handles.values()])
    if title:
        fig.suptitle(title)
    return fig


def _interpolate_states(traj: Trajectory, times: np.ndarray) -> np.ndarray:
    """States at ``times`` by linear interpolation between samples, shape (len(times), 8).

    At an event (two samples with equal time) the later sample is used.
    """
    t = np.asarray(traj.t, dtype=float)
    s = np.asarray(traj.state, dtype=float)
    i = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
    j = np.minimum(i + 1, len(t) - 1)
    dt = t[j] - t[i]
    w = np.where(dt > 0, (times - t[i]) / np.where(dt > 0, dt, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)[:, None]
    return (1.0 - w) * s[i] + w * s[j]


def frame_times(t_start: float, t_end: float, spacing: float, include_end: bool = False) -> np.ndarray:
    """Times [s] of the frames `frames_figure` draws: ``t_start``, ``t_start + spacing``, ... up
    to ``t_end``, and ``t_end`` itself when ``include_end`` (e.g. the moment a run ends)."""
    if spacing <= 0:
        raise ValueError("spacing must be positive")
    times = t_start + spacing * np.arange(int(np.floor((t_end - t_start) / spacing + 1e-9)) + 1)
    if include_end and t_end - times[-1] > 1e-9 * max(1.0, abs(t_end)):
        times = np.append(times, t_end)
    return times


def frames_figure(
    traj: Trajectory,
    p: RobotParameters,
    *,
    spacing: float = 0.08,
    t_start: float | None = None,
    t_end: float | None = None,
    include_end: bool = False,
    title: str | None = None,
) -> Figure:
    """The robot drawn every ``spacing`` seconds in one axes (the paper's Figures 6 and 8).

    Links are lines, the three masses dots with area proportional to mass; frames are
    coloured by time (colorbar ``t [s]``); the foot path is drawn thin and the ground at y = 0.
    ``include_end`` adds a last frame at ``t_end`` (see `frame_times`).
    """
    t = np.asarray(traj.t, dtype=float)
    t0 = float(t[0]) if t_start is None else float(t_start)
    t1 = float(t[-1]) if t_end is None else float(t_end)
    times = frame_times(t0, t1, spacing, include_end)
    states = _interpolate_states(traj, times)
    pos = positions(p, states.T)

    window = (t >= t0) & (t <= t1)
    path = positions(p, traj.state[window].T)

    pts = np.concatenate([pos.foot, pos.joint, pos.tip, path.foot], axis=1)
    xmin, xmax = float(np.min(pts[0])), float(np.max(pts[0]))
    ymin, ymax = min(float(np.min(pts[1])), 0.0), float(np.max(pts[1]))
    pad = 0.08 * max(xmax - xmin, ymax - ymin, 0.5)
    xlo, xhi, ylo, yhi = xmin - pad, xmax + pad, ymin - 0.6 * pad, ymax + pad
    aspect = (xhi - xlo) / (yhi - ylo)
    height = 5.0
    width = float(np.clip(height * aspect + 1.6, 5.0, 13.0))
    fig = _new_figure((width, height))
    ax = fig.subplots()

    ax.axhspan(ylo, 0.0, facecolor="0.85", edgecolor="none", zorder=0)
    ax.axhline(0.0, color="k", linewidth=1.2, zorder=1)
    ax.plot(path.foot[0], path.foot[1], color="0.35", linewidth=0.9, linestyle="--", label="foot path", zorder=2)

    cmap = _FRAME_CMAP
    norm = Normalize(vmin=times[0], vmax=max(times[-1], times[0] + 1e-9))
    masses = (p.m1, p.m2, p.m3)
    crowded = len(times) > 20  # many frames: thinner, smaller, translucent so they stay legible
    scale = (45.0 if crowded else 90.0) / max(masses)
    lw, alpha = (1.0, 0.7) if crowded else (1.6, 0.9)
    for k, tk in enumerate(times):
        c = cmap(norm(tk))
        xs = [pos.foot[0, k], pos.joint[0, k], pos.tip[0, k]]
        ys = [pos.foot[1, k], pos.joint[1, k], pos.tip[1, k]]
        ax.plot(xs, ys, color=c, linewidth=lw, alpha=alpha, zorder=3, solid_capstyle="round")
        ax.scatter(xs, ys, s=[m * scale for m in masses], color=c, edgecolors="k", linewidths=0.3,
                   alpha=min(1.0, alpha + 0.1), zorder=4)

    ax.set_xlim(xlo, xhi)
    ax.set_ylim(ylo, yhi)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, linewidth=0.4, alpha=0.4)
    handles = [
        Line2D([], [], color="0.35", linewidth=0.9, linestyle="--", label="foot path"),
        Line2D([], [], marker="o", color="w", markerfacecolor="0.5", markeredgecolor="k",
               markersize=np.sqrt(p.m1 * scale), label=f"foot m1 = {p.m1:g} kg"),
        Line2D([], [], marker="o", color="w", markerfacecolor="0.5", markeredgecolor="k",
               markersize=np.sqrt(max(p.m2, p.m3) * scale), label=f"joint/tip {p.m2:g}/{p.m3:g} kg"),
    ]
    ax.legend(handles=handles, loc="best", fontsize="small", framealpha=0.85)
    cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.85)
    cb.set_label("t [s]")
    ax.set_title(title if title else f"frames every {spacing:g} s", fontsize="medium")
    return fig


def forces_figure(
    curves: Sequence[tuple[str, np.ndarray, np.ndarray]],
    p: RobotParameters,
    *,
    title: str | None = None,
) -> Figure:
    """Fy against Fx for each ``(label, Fx, Fy)`` curve with the static friction cone (Figure 4).

    The cone boundary Fy = |Fx| / mu_s is dot-dashed; the line Fy = 0 (below which the
    foot would need to be pulled down) is drawn solid grey.
    """
    fig = _new_figure((6.5, 5.0), layout="constrained")
    ax = fig.subplots()
    styles = ["--", "-", ":", (0, (6, 2, 1, 2, 1, 2))]
    fx_all, fy_all = [], []
    for k, (label, fx, fy) in enumerate(curves):
        fx = np.asarray(fx, dtype=float)
        fy = np.asarray(fy, dtype=float)
        ax.plot(fx, fy, linestyle=styles[k % len(styles)], color=f"C{k}", linewidth=1.5, label=label, zorder=3)
        fx_all.append(fx)
        fy_all.append(fy)
    fx_cat = np.concatenate(fx_all) if fx_all else np.array([-1.0, 1.0])
    fy_cat = np.concatenate(fy_all) if fy_all else np.array([0.0, 1.0])
    fx_cat, fy_cat = fx_cat[np.isfinite(fx_cat)], fy_cat[np.isfinite(fy_cat)]
    half = max(float(np.max(np.abs(fx_cat))) if fx_cat.size else 1.0, 1e-9) * 1.15
    ylo = min(float(np.min(fy_cat)) if fy_cat.size else 0.0, 0.0)
    yhi = max(float(np.max(fy_cat)) if fy_cat.size else 1.0, 0.0)
    ypad = 0.08 * max(yhi - ylo, 1e-9)
    ylo, yhi = ylo - ypad, yhi + ypad

    if p.mu_s > 0:
        fx_line = np.linspace(-half, half, 201)
        cone = np.abs(fx_line) / p.mu_s
        ax.fill_between(fx_line, cone, max(yhi, float(cone.max())), color="#d8f3dc", zorder=0,
                        label="inside static cone")
        ax.plot(fx_line, cone, color="k", linestyle="-.", linewidth=1.2,
                label=rf"cone $F_y = |F_x|/\mu_s$ ($\mu_s$ = {p.mu_s:g})", zorder=2)
    else:
        ax.axvline(0.0, color="k", linestyle="-.", linewidth=1.2, label=r"cone ($\mu_s$ = 0)")
    ax.axhline(0.0, color="0.4", linewidth=1.0, label=r"$F_y = 0$", zorder=1)
    ax.set_xlim(-half, half)
    ax.set_ylim(ylo, yhi)
    ax.set_xlabel(r"$F_x$ [N]")
    ax.set_ylabel(r"$F_y$ [N]")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    handles, _ = ax.get_legend_handles_labels()
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 3),
               fontsize="small", frameon=False)
    ax.set_title(title if title else "Constraint force on the foot", fontsize="medium")
    return fig


def forces_time_figure(traj: Trajectory, p: RobotParameters, *, title: str | None = None) -> Figure:
    """Fx, Fy [N], cone margin mu_s Fy - |Fx| [N] and torque u [N m] versus t, mode-shaded.

    A negative cone margin means the static friction cone is violated (the foot must slide);
    Fy is zero in flight.
    """
    fig = _new_figure((7.5, 7.5))
    axes = fig.subplots(4, 1, sharex=True)
    t = np.asarray(traj.t, dtype=float)
    fx, fy = traj.force[:, 0], traj.force[:, 1]
    margin = p.mu_s * fy - np.abs(fx)
    series = [
        (fx, r"$F_x$ [N]", "C0"),
        (fy, r"$F_y$ [N]", "C1"),
        (margin, r"$\mu_s F_y - |F_x|$ [N]", "C2"),
        (np.asarray(traj.u, dtype=float), r"$u$ [N m]", "C4"),
    ]
    mode_handles: dict[Mode, Patch] = {}
    event_handles: dict[str, Line2D] = {}
    for ax, (y, name, colour) in zip(axes, series):
        mode_handles.update(_shade_modes(ax, traj))
        event_handles.update(_mark_events(ax, traj))
        ax.axhline(0.0, color="0.5", linewidth=0.7, zorder=1)
        ax.plot(t, y, color=colour, linewidth=1.4, zorder=3)
        ax.set_ylabel(name)
        ax.grid(True, linewidth=0.4, alpha=0.5)
    axes[-1].set_xlabel("t [s]")
    if len(t):
        axes[-1].set_xlim(t[0], t[-1])
    _time_legend(fig, [*mode_handles.values(), *event_handles.values()])
    if title:
        fig.suptitle(title)
    return fig


def sweep_figure(
    values: Sequence[float],
    outcomes: Sequence[str],
    metric_values: Sequence[float | None] | None,
    *,
    parameter_label: str,
    metric_label: str,
    title: str | None = None,
) -> Figure:
    """Outcome category (top) and a metric (bottom) versus the swept parameter.

    Points are coloured by outcome category; missing metrics (None/NaN, e.g. no take-off)
    are left out of the bottom panel. With ``metric_values=None`` only the top panel is drawn.
    """
    v = np.asarray(values, dtype=float)
    outcomes = [str(o) for o in outcomes]
    if len(outcomes) != len(v):
        raise ValueError("values and outcomes differ in length")
    order = np.argsort(v, kind="stable")
    v = v[order]
    outcomes = [outcomes[i] for i in order]
    categories = list(dict.fromkeys(outcomes))
    colour = {c: f"C{k % 10}" for k, c in enumerate(categories)}
    code = np.array([categories.index(o) for o in outcomes], dtype=float)

    has_metric = metric_values is not None
    fig = _new_figure((7.0, 5.5 if has_metric else 3.0), layout="constrained")
    axes = fig.subplots(2 if has_metric else 1, 1, sharex=True, squeeze=False)[:, 0]

    ax = axes[0]
    ax.step(v, code, where="mid", color="0.7", linewidth=0.8, zorder=1)
    for c in categories:
        sel = np.array([o == c for o in outcomes])
        ax.scatter(v[sel], code[sel], color=colour[c], s=36, zorder=3, label=c, edgecolors="k", linewidths=0.4)
    ax.set_yticks(range(len(categories)), categories)
    ax.set_ylim(-0.6, len(categories) - 0.4)
    ax.set_ylabel("outcome")
    ax.grid(True, axis="x", linewidth=0.4, alpha=0.5)

    if has_metric:
        m = np.array([np.nan if x is None else float(x) for x in metric_values], dtype=float)
        if len(m) != len(order):
            raise ValueError("values and metric_values differ in length")
        m = m[order]
        ax2 = axes[1]
        ok = np.isfinite(m)
        ax2.plot(v[ok], m[ok], color="0.6", linewidth=0.9, zorder=1)
        for c in categories:
            sel = np.array([o == c for o in outcomes]) & ok
            if sel.any():
                ax2.scatter(v[sel], m[sel], color=colour[c], s=36, zorder=3, label=c, edgecolors="k",
                            linewidths=0.4)
        ax2.set_ylabel(metric_label)
        ax2.grid(True, linewidth=0.4, alpha=0.5)
        ax2.legend(fontsize="small", title="outcome", title_fontsize="small", framealpha=0.9)
    axes[-1].set_xlabel(parameter_label)
    if title:
        fig.suptitle(title)
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG at 120 dpi (creating parent directories) and release it.

    The figure is laid out and drawn once on an Agg canvas (``Figure.savefig`` lays it out
    in a draw of its own first) and its pixels written as they are.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.set_dpi(DPI)
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    imsave(path, canvas.buffer_rgba(), format="png", origin="upper", dpi=DPI,
           pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    fig.clear()
    return path
