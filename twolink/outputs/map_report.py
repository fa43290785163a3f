"""``report.md`` of a gait map, rendered from its summary (``summary.json``) and figure list.

Sections: the grid; the outcomes and reasons with their counts; the figures; the hopping
region (its extent along each key, and along the second key for each value of the first);
the best points by the documented criteria, each with the ``twolink run`` command that
reproduces it; the hop most like the paper, statement by statement; expectations; provenance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .report import _table, format_value

__all__ = ["render_map_report"]


def _with_unit(value: Any, unit: str) -> str:
    text = format_value(value, 5)
    return f"{text} {unit}" if unit and value is not None else text


def _values_text(values: Sequence[Any]) -> str:
    if len(values) <= 6:
        return ", ".join(format_value(v, 5) for v in values)
    return f"{format_value(values[0], 5)}, {format_value(values[1], 5)}, ..., {format_value(values[-1], 5)}"


def render_map_report(summary: Mapping[str, Any], figures: Sequence[tuple[str, str]]) -> str:
    """Markdown report of a map (see the module docstring)."""
    m = summary["metrics"]
    grid = summary["grid"]
    units = summary.get("units") or {}
    keys = [a["key"] for a in grid]
    lines = [f"# {summary['name']}", ""]
    if summary.get("description"):
        lines += [summary["description"].strip(), ""]
    stats = summary.get("points") or {}
    lines += [f"A map of {m['n_points']} points ({summary['point_kind']} runs, controller "
              f"{summary.get('controller')}): {stats.get('computed', 0)} computed, {stats.get('cached', 0)} "
              f"from the cache, {stats.get('invalid', 0)} invalid.", ""]

    lines += ["## Grid", ""]
    lines += _table(["key", "unit", "values", "count"],
                    [[a["key"], units.get(a["key"], "") or "—", _values_text(a["values"]), len(a["values"])]
                     for a in grid])
    lines += ["", "The first key varies slowest; every other spec value is the spec's own.", ""]

    lines += ["## Outcomes", ""]
    rc = summary.get("category_counts") or {}
    lines += _table(["outcome: reason", "points"], [[c, n] for c, n in rc.items()])
    lines += [""]

    for caption, path in figures:
        lines += [f"![{caption}]({path})", "", f"*{caption}*", ""]

    lines += ["## Hopping region", ""]
    if not m.get("hop_count"):
        lines += ["No point hopped.", ""]
    else:
        lines += [f"{m['hop_count']} of {m['n_points']} points hopped (outcome `hopped`: took off, landed in "
                  "the take-off configuration and returned to the equilibrium).", ""]
        lines += _table(["key", "smallest hopping value", "largest hopping value"],
                        [[e["key"], _with_unit(e["min"], units.get(e["key"], "")),
                          _with_unit(e["max"], units.get(e["key"], ""))] for e in m["hop_extent"]])
        lines += [""]
        band = [b for b in m.get("hop_band") or [] if b["hops"]]
        if band and len(keys) >= 2:
            lines += [f"Along {keys[1]} for each {keys[0]} with a hop:", ""]
            lines += _table([keys[0], f"{keys[1]} from", "to", "hops / points"],
                            [[_with_unit(b["value"], units.get(keys[0], "")),
                              _with_unit(b["min"], units.get(keys[1], "")),
                              _with_unit(b["max"], units.get(keys[1], "")), f"{b['hops']} / {b['points']}"]
                             for b in band])
            lines += [""]

    best = m.get("best") or {}
    if best:
        lines += ["## Best points", "",
                  "Among the hopping points (ties: the lower index); each command runs the point alone "
                  "with all its outputs (recording, dataset, report).", ""]
        for name, b in best.items():
            unit = summary.get("metric_units", {}).get(b["metric"], "")
            where = ", ".join(f"{k} = {format_value(v, 6)}" for k, v in b["values"].items())
            lines += [f"- **{name}** ({b['what']}; {b['sense']} {b['metric']}): {b['metric']} = "
                      f"{_with_unit(b['value'], unit)} at point {b['index']} ({where})", "",
                      "  ```sh", f"  {b['command']}", "  ```", ""]

    pl = m.get("paper_like")
    if pl is not None or "paper_like" in m:
        lines += ["## The hop most like the paper (Section 3.2)", ""]
        if pl is None:
            lines += ["No point took off.", ""]
        else:
            where = ", ".join(f"{k} = {format_value(v, 6)}" for k, v in pl["values"].items())
            lines += [f"Point {pl['index']} ({where}, outcome `{pl['outcome']}`) agrees with {pl['agrees']} of "
                      f"{pl['of']} statements, the most of the {pl['candidates']} points that took off "
                      "(ties: the advance closest to 0.4 m). Criteria as in a single hop's report.", ""]
            lines += _table(["statement (paper)", "criterion", "measured", "verdict"],
                            [[s["statement"], s["criterion"] or "—", s["measured"], s["verdict"]]
                             for s in pl["statements"]])
            lines += ["", "```sh", pl["command"], "```", ""]
            missing = [s["statement"] for s in pl["statements"] if s["verdict"] != "agrees"]
            if missing:
                lines += ["Statements this point does not meet: " + "; ".join(missing) + ".", ""]

    exps = summary.get("expectations") or []
    if exps:
        lines += ["## Expectations", ""]
        lines += _table(["metric", "condition", "value", "result"],
                        [[e["metric"], e["condition"], format_value(e["value"]), "pass" if e["passed"] else
                          f"FAIL: {e['message']}"] for e in exps])
        lines += [""]

    prov = summary.get("provenance") or {}
    lines += ["## Provenance", "",
              f"twolink {prov.get('twolink')}, code version {summary.get('code_version')}, git "
              f"{prov.get('git_commit') or '—'}{' (dirty)' if prov.get('git_dirty') else ''}, Python "
              f"{prov.get('python')}; {format_value(prov.get('wall_time_s'))} s wall time on "
              f"{summary.get('executor', '—')}.", ""]
    return "\n".join(lines)
