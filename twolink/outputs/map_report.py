"""The sections a gait map adds to its ``report.md`` (the runner renders the rest).

From the map's summary (``summary.json``): the grid; the outcomes and reasons with their
counts; the hopping region (its extent along each key, and along the second key for each
value of the first); the best points by the documented criteria, each with the ``twolink
run`` command that reproduces it; the hop most like the paper, statement by statement.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .report import format_value, markdown_table

__all__ = ["map_sections"]


def _with_unit(value: Any, unit: str) -> str:
    text = format_value(value, 5)
    return f"{text} {unit}" if unit and value is not None else text


def _values_text(values: Sequence[Any]) -> str:
    if len(values) <= 6:
        return ", ".join(format_value(v, 5) for v in values)
    return f"{format_value(values[0], 5)}, {format_value(values[1], 5)}, ..., {format_value(values[-1], 5)}"


def map_sections(summary: Mapping[str, Any]) -> list[tuple[str, list[str]]]:
    """The map's own report sections, ``(title, markdown lines)``: grid, outcomes, hopping
    region, best points, the hop most like the paper."""
    m = summary["metrics"]
    grid = summary["grid"]
    units = summary.get("units") or {}
    keys = [a["key"] for a in grid]
    stats = summary.get("points") or {}
    sections: list[tuple[str, list[str]]] = []

    # How the points ran (computed or from the point cache, on which executor) and the code
    # version that keys the cache change with every code edit or cache state, not with the
    # results: they are in summary.json, so report.md depends only on the code's results and the spec.
    lines = [f"A map of {m['n_points']} points ({summary['point_kind']} runs, controller "
             f"{summary.get('controller')}), {stats.get('invalid', 0)} invalid. How they ran (computed or "
             "from the point cache, the executor) and the code version that keys the cache are in "
             "`summary.json` (`points`, `executor`, `code_version`).", ""]
    lines += markdown_table(["key", "unit", "values", "count"],
                            [[a["key"], units.get(a["key"], "") or "—", _values_text(a["values"]), len(a["values"])]
                             for a in grid])
    lines += ["", "The first key varies slowest; every other spec value is the spec's own."]
    sections.append(("Grid", lines))

    rc = summary.get("category_counts") or {}
    sections.append(("Outcomes", markdown_table(["outcome: reason", "points"], [[c, n] for c, n in rc.items()])))

    if not m.get("hop_count"):
        lines = ["No point hopped."]
    else:
        lines = [f"{m['hop_count']} of {m['n_points']} points hopped (outcome `hopped`: took off, landed in "
                 "the take-off configuration and returned to the equilibrium).", ""]
        lines += markdown_table(["key", "smallest hopping value", "largest hopping value"],
                                [[e["key"], _with_unit(e["min"], units.get(e["key"], "")),
                                  _with_unit(e["max"], units.get(e["key"], ""))] for e in m["hop_extent"]])
        band = [b for b in m.get("hop_band") or [] if b["hops"]]
        if band and len(keys) >= 2:
            lines += ["", f"Along {keys[1]} for each {keys[0]} with a hop:", ""]
            lines += markdown_table([keys[0], f"{keys[1]} from", "to", "hops / points"],
                                    [[_with_unit(b["value"], units.get(keys[0], "")),
                                      _with_unit(b["min"], units.get(keys[1], "")),
                                      _with_unit(b["max"], units.get(keys[1], "")), f"{b['hops']} / {b['points']}"]
                                     for b in band])
    sections.append(("Hopping region", lines))

    best = m.get("best") or {}
    if best:
        lines = ["Among the hopping points (ties: the lower index); each command runs the point alone "
                 "with all its outputs (recording, dataset, report).", ""]
        for name, b in best.items():
            unit = (summary.get("metric_units") or {}).get(b["metric"], "")
            where = ", ".join(f"{k} = {format_value(v, 6)}" for k, v in b["values"].items())
            lines += [f"- **{name}** ({b['what']}; {b['sense']} {b['metric']}): {b['metric']} = "
                      f"{_with_unit(b['value'], unit)} at point {b['index']} ({where})", "",
                      "  ```sh", f"  {b['command']}", "  ```", ""]
        sections.append(("Best points", lines[:-1]))

    if "paper_like" in m:
        pl = m["paper_like"]
        if pl is None:
            lines = ["No point took off."]
        else:
            where = ", ".join(f"{k} = {format_value(v, 6)}" for k, v in pl["values"].items())
            lines = [f"Point {pl['index']} ({where}, outcome `{pl['outcome']}`) agrees with {pl['agrees']} of "
                     f"{pl['of']} statements, the most of the {pl['candidates']} points that took off "
                     "(ties: the advance closest to 0.4 m); the statements, criteria (those of a single hop's "
                     "report), measured values and verdicts are under \"Compared with the paper\" above. "
                     "To run it alone:", "", "```sh", pl["command"], "```"]
            missing = [s["statement"] for s in pl["statements"] if s["verdict"] != "agrees"]
            if missing:
                lines += ["", "Statements this point does not meet: " + "; ".join(missing) + "."]
        sections.append(("The hop most like the paper (Section 3.2)", lines))
    return sections
