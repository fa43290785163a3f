"""What a map's rows say: counts, the hopping region, the best points, the most paper-like hop.

Pure functions of the rows of a map (`twolink.experiment.points`); the map's summary and
report are made from them.

Best points (among the points with outcome ``hopped``; a point without the metric is
skipped; ties go to the lower index), `BEST_CRITERIA`:

* ``largest_advance``: the largest foot advance [m];
* ``largest_foot_clearance``: the largest lowest foot height in flight [m] (the foot stays
  clearest of the ground);
* ``smallest_takeoff_error``: the take-off state closest to the desired state [rad];
* ``smallest_peak_torque``: the gentlest hop, the smallest peak |u| [N m].

The hop most like the paper (`paper_like`): every point that took off is judged against the
statements of the paper's Section 3.2 by `twolink.outputs.report.paper_comparison` (the same
criteria and tolerances as a single hop's report, `PAPER_CRITERIA`); the score is the number
of statements it agrees with, ties broken by the distance of the advance from the paper's
0.4 m, then by index.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ..outputs.report import AGREES, PAPER_CRITERIA, paper_comparison
from .metrics import MAP_POINT_OUTCOMES

__all__ = ["BEST_CRITERIA", "HOPPED", "category", "best_points", "hop_band", "hop_extent", "map_metrics", "paper_like"]

HOPPED = "hopped"
#: name -> (metric, "max" or "min", what it means).
BEST_CRITERIA: dict[str, tuple[str, str, str]] = {
    "largest_advance": ("advance", "max", "the farthest hop"),
    "largest_foot_clearance": ("min_clearance_foot", "max", "the foot stays clearest of the ground in flight"),
    "smallest_takeoff_error": ("takeoff_tracking_error", "min", "the take-off state closest to the desired one"),
    "smallest_peak_torque": ("peak_torque", "min", "the gentlest hop (smallest peak joint torque)"),
}


def category(row: Mapping[str, Any]) -> str:
    """``outcome`` or ``outcome: reason`` when the reason says more than the outcome."""
    outcome, reason = row["outcome"], row.get("reason")
    return outcome if not reason or reason == outcome else f"{outcome}: {reason}"


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _counts(rows: Sequence[Mapping[str, Any]], name: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in rows:
        out[r[name]] = out.get(r[name], 0) + 1
    return dict(sorted(out.items()))


def hop_extent(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> list[dict[str, Any]]:
    """For each grid key: the smallest and largest value at which some point hopped."""
    hops = [r for r in rows if r["outcome"] == HOPPED]
    out = []
    for key in keys:
        values = [r[key] for r in hops]
        entry: dict[str, Any] = {"key": key, "count": len(values)}
        if values and _numeric(values):
            entry.update(min=min(values), max=max(values))
        else:
            entry.update(min=None, max=None)
        out.append(entry)
    return out


def hop_band(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> list[dict[str, Any]]:
    """For each value of the first key: the range of the second key where points hopped."""
    if len(keys) < 2:
        return []
    k0, k1 = keys[0], keys[1]
    out = []
    firsts: list[Any] = []
    for r in rows:  # the first key's values in grid order (values may be lists: no set)
        if r[k0] not in firsts:
            firsts.append(r[k0])
    for v0 in firsts:
        here = [r for r in rows if r[k0] == v0]
        hops = [r[k1] for r in here if r["outcome"] == HOPPED]
        entry = {"value": v0, "hops": len(hops), "points": len(here), "min": None, "max": None}
        if hops and _numeric(hops):
            entry.update(min=min(hops), max=max(hops))
        out.append(entry)
    return out


def _point(row: Mapping[str, Any], keys: Sequence[str]) -> dict[str, Any]:
    return {"index": row["index"], "values": {k: row[k] for k in keys}}


def best_points(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The best hopping point by each of `BEST_CRITERIA` (criteria without a candidate are left out)."""
    hops = [r for r in rows if r["outcome"] == HOPPED]
    out = {}
    for name, (metric, sense, what) in BEST_CRITERIA.items():
        cands = [r for r in hops if isinstance(r.get(metric), (int, float)) and math.isfinite(r[metric])]
        if not cands:
            continue
        sign = -1.0 if sense == "max" else 1.0
        best = min(cands, key=lambda r: (sign * r[metric], r["index"]))
        out[name] = {**_point(best, keys), "metric": metric, "value": best[metric], "sense": sense, "what": what}
    return out


def paper_like(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> dict[str, Any] | None:
    """The point that took off and agrees with the most Section 3.2 statements (None if none took off)."""
    scored = []
    for r in rows:
        if r.get("takeoff_time") is None:
            continue
        _, statements = paper_comparison({"kind": "simulate", "controller": "hop", "metrics": r})
        agrees = sum(1 for s in statements if s[2] == AGREES)
        adv = r.get("advance")
        distance = abs(adv - PAPER_CRITERIA["advance_expected"]) if isinstance(adv, (int, float)) else math.inf
        scored.append(((-agrees, distance, r["index"]), r, statements, agrees))
    if not scored:
        return None
    _, row, statements, agrees = min(scored, key=lambda s: s[0])
    return {
        **_point(row, keys), "outcome": row["outcome"], "agrees": agrees, "of": len(statements),
        "statements": [{"statement": s, "measured": m, "verdict": v, "criterion": c} for s, m, v, c in statements],
        "candidates": len(scored),
    }


def map_metrics(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], point_kind: str,
                controller: str) -> dict[str, Any]:
    """The map's summary metrics (what its ``expect`` checks and its report shows).

    ``outcome_counts`` has every outcome a point can have (`MAP_POINT_OUTCOMES`), zero when no
    point had it (as a sweep's), so that ``expect`` can name any of them.
    """
    counts = _counts(rows, "outcome")
    metrics: dict[str, Any] = {
        "n_points": len(rows),
        "keys": list(keys),
        "outcome_counts": {o: counts.get(o, 0) for o in sorted(MAP_POINT_OUTCOMES | set(counts))},
        "reason_counts": _counts(rows, "reason"),
        "hop_count": sum(1 for r in rows if r["outcome"] == HOPPED),
        "hop_extent": hop_extent(rows, keys),
        "hop_band": hop_band(rows, keys),
        "best": best_points(rows, keys),
    }
    if point_kind == "simulate" and controller == "hop":
        metrics["paper_like"] = paper_like(rows, keys)
    return metrics
