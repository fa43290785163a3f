"""Figures of a gait map: the outcome of every point, and metrics over the hopping points.

Pure functions of the map's rows (as `twolink.experiment.points.evaluate_point` makes them,
with the grid keys as columns), built without pyplot like `twolink.outputs.figures`.

* `outcome_map_figure` - one cell per point over the first two grid keys, coloured by its
  outcome and reason (legend), one panel per combination of any further keys;
* `metric_maps_figure` - heat maps of continuous metrics over the hopping points (other
  points grey).

Numeric axes are drawn at their values (cells span half-way to the neighbours, so uneven
grids are drawn as they are); other axes at their index, labelled with the values.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from .figures import DPI
from .report import format_value

__all__ = ["CATEGORY_COLOURS", "MAX_PANELS", "category_colours", "metric_maps_figure", "outcome_map_figure"]

#: Most panels (combinations of the third and further keys) drawn in one figure.
MAX_PANELS = 6
#: Fixed colours of known reasons and outcomes, so maps compare at a glance.
CATEGORY_COLOURS: dict[str, str] = {
    "hopped": "#2a9d8f", "slid": "#8ecae6", "stood": "#d9ed92", "completed": "#b7e4c7",
    "eq6_no_solution": "#f4a261", "no_clear_leg_motion": "#e76f51", "com_not_rising": "#e9c46a",
    "torque_limit": "#9d4edd", "early_touchdown": "#6d597a", "fell": "#463f3a",
    "decoupling_near_zero": "#c9184a", "chattering": "#ff8fab", "integration_failed": "#000000",
    "landed_off_configuration": "#577590", "landed_not_recovered": "#90be6d",
    "hopped_repeatedly": "#1d3557", "in_flight": "#48cae4",
    "torque_lifts_foot_at_start": "#9a031e", "thrown_off": "#9a031e",
    "build_error": "#bdbdbd", "invalid": "#e0e0e0",
}


def _category(row: Mapping[str, Any]) -> str:
    outcome, reason = row["outcome"], row.get("reason")
    return outcome if not reason or reason == outcome else f"{outcome}: {reason}"


def category_colours(categories: Sequence[str]) -> dict[str, str]:
    """A colour per category: by its reason if known, else its outcome, else from tab20."""
    out, spare = {}, itertools.cycle(colormaps["tab20"].colors)
    for c in categories:
        outcome, _, reason = c.partition(": ")
        colour = CATEGORY_COLOURS.get(reason) or CATEGORY_COLOURS.get(outcome)
        out[c] = colour if colour is not None else next(spare)
    return out


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _edges(values: Sequence[Any]) -> tuple[np.ndarray, np.ndarray, list[str] | None]:
    """Cell centres, cell edges and (for a non-numeric axis) tick labels."""
    if _numeric(values) and len(set(values)) == len(values):
        c = np.asarray(values, dtype=float)
        order = np.argsort(c)
        s = c[order]
        if len(s) == 1:
            half = 0.5 * (abs(s[0]) or 1.0) * 0.1
            e = np.array([s[0] - half, s[0] + half])
        else:
            mid = 0.5 * (s[1:] + s[:-1])
            e = np.r_[s[0] - (mid[0] - s[0]), mid, s[-1] + (s[-1] - mid[-1])]
        centres = np.empty_like(c)
        centres[order] = s
        return centres, e, None
    n = len(values)
    return np.arange(n, dtype=float), np.arange(n + 1, dtype=float) - 0.5, [format_value(v, 4) for v in values]


def _slices(rows: Sequence[Mapping[str, Any]], axes: Sequence[tuple[str, Sequence[Any]]]):
    """(title, rows of the slice) for each combination of the third and further keys."""
    rest = axes[2:]
    if not rest:
        return [("", list(rows))], 1
    combos = list(itertools.product(*(v for _, v in rest)))
    out = []
    for combo in combos[:MAX_PANELS]:
        sel = [r for r in rows if all(r[k] == v for (k, _), v in zip(rest, combo))]
        out.append((", ".join(f"{k} = {format_value(v, 4)}" for (k, _), v in zip(rest, combo)), sel))
    return out, len(combos)


def _grid(rows: Sequence[Mapping[str, Any]], axes, value) -> np.ndarray:
    """(len(y), len(x)) array of ``value(row)`` over the first two keys."""
    (kx, vx), (ky, vy) = axes[0], axes[1]
    ix = {json_key(v): i for i, v in enumerate(vx)}
    iy = {json_key(v): i for i, v in enumerate(vy)}
    out = np.full((len(vy), len(vx)), np.nan, dtype=object)
    for r in rows:
        out[iy[json_key(r[ky])], ix[json_key(r[kx])]] = value(r)
    return out


def json_key(v: Any) -> Any:
    """A hashable stand-in of a grid value (lists become tuples)."""
    if isinstance(v, list):
        return tuple(json_key(x) for x in v)
    if isinstance(v, dict):
        return tuple(sorted((k, json_key(x)) for k, x in v.items()))
    return v


def _label(key: str, unit: str) -> str:
    return f"{key} [{unit}]" if unit else key


def _setup_axis(ax, axes, units: Mapping[str, str]) -> tuple[np.ndarray, np.ndarray]:
    (kx, vx), (ky, vy) = axes[0], axes[1]
    cx, ex, lx = _edges(vx)
    cy, ey, ly = _edges(vy)
    ax.set_xlabel(_label(kx, units.get(kx, "")))
    ax.set_ylabel(_label(ky, units.get(ky, "")))
    if lx is not None:
        ax.set_xticks(cx, lx, rotation=30, ha="right")
    if ly is not None:
        ax.set_yticks(cy, ly)
    return (cx, ex), (cy, ey)


def _mesh(values_grid: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
    """Reorder the grid so both axes increase (pcolormesh needs monotonic edges)."""
    return values_grid[np.argsort(cy)][:, np.argsort(cx)]


def outcome_map_figure(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[tuple[str, Sequence[Any]]],
    units: Mapping[str, str], *, title: str | None = None,
) -> Figure:
    """One cell per point over the first two keys, coloured by ``outcome: reason``, with a legend."""
    if len(axes) < 2:
        raise ValueError("an outcome map needs two grid keys")
    categories = sorted({_category(r) for r in rows})
    colours = category_colours(categories)
    cmap = ListedColormap([colours[c] for c in categories])
    slices, total = _slices(rows, axes)
    fig = Figure(figsize=(6.2 + 2.4, 4.6 * len(slices)), dpi=DPI, layout="constrained")
    panels = fig.subplots(len(slices), 1, squeeze=False)[:, 0]
    for ax, (label, sel) in zip(panels, slices):
        (cx, ex), (cy, ey) = _setup_axis(ax, axes, units)
        codes = _grid(sel, axes, lambda r: categories.index(_category(r))).astype(float)
        ax.pcolormesh(ex, ey, np.ma.masked_invalid(_mesh(codes, cx, cy)), cmap=cmap, vmin=-0.5,
                      vmax=len(categories) - 0.5, edgecolors="face", linewidth=0)
        if label:
            ax.set_title(label, fontsize=9)
    counts = {c: sum(1 for r in rows if _category(r) == c) for c in categories}
    handles = [Patch(facecolor=colours[c], edgecolor="0.3", linewidth=0.4, label=f"{c} ({counts[c]})")
               for c in categories]
    fig.legend(handles=handles, loc="outside right upper", fontsize=8, title="outcome: reason (points)",
               title_fontsize=8, frameon=False)
    suptitle = title or "Outcome of each point"
    if total > len(slices):
        suptitle += f" (first {len(slices)} of {total} combinations of the further keys)"
    fig.suptitle(suptitle, fontsize=10)
    return fig


def metric_maps_figure(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[tuple[str, Sequence[Any]]], units: Mapping[str, str],
    metrics: Sequence[tuple[str, str]], *, hopped: str = "hopped", title: str | None = None,
) -> Figure:
    """Heat maps of ``metrics`` (name, unit) over the points with outcome ``hopped``; others grey."""
    if len(axes) < 2:
        raise ValueError("metric maps need two grid keys")
    slices, total = _slices(rows, axes)
    ncol = min(2, len(metrics))
    nrow_per = -(-len(metrics) // ncol)
    fig = Figure(figsize=(5.2 * ncol, 3.9 * nrow_per * len(slices)), dpi=DPI, layout="constrained")
    grid = fig.subplots(nrow_per * len(slices), ncol, squeeze=False)
    for s, (label, sel) in enumerate(slices):
        for k, (name, unit) in enumerate(metrics):
            ax = grid[s * nrow_per + k // ncol, k % ncol]
            (cx, ex), (cy, ey) = _setup_axis(ax, axes, units)

            def value(r: Mapping[str, Any], name: str = name) -> float:
                v = r.get(name)
                return float(v) if r["outcome"] == hopped and isinstance(v, (int, float)) else np.nan

            data = _mesh(_grid(sel, axes, value).astype(float), cx, cy)
            ax.set_facecolor("0.88")
            mesh = ax.pcolormesh(ex, ey, np.ma.masked_invalid(data), cmap="viridis", edgecolors="face", linewidth=0)
            fig.colorbar(mesh, ax=ax, label=_label(name, unit))
            ax.set_title(f"{name}" + (f" ({label})" if label else ""), fontsize=9)
        for k in range(len(metrics), nrow_per * ncol):
            grid[s * nrow_per + k // ncol, k % ncol].set_visible(False)
    suptitle = title or f"Metrics of the {hopped} points (grey: other outcomes)"
    if total > len(slices):
        suptitle += f"; first {len(slices)} of {total} combinations of the further keys"
    fig.suptitle(suptitle, fontsize=10)
    return fig
