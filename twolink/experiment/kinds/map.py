"""``kind: map``: one experiment over a grid of two or more spec keys (the gait atlas).

The spec is an ordinary spec of the point's kind with ``kind: map`` and a ``grid:`` section
(`twolink.experiment.grid`; format in ``docs/map.md``). Every point runs through
`twolink.experiment.points.evaluate_point` (build, simulate, metrics; no files per point),
cached and on a local pool or a Dask cluster (`twolink.experiment.map_run`; how is set by
`map_run.execution`, from ``twolink run --jobs/--scheduler/--no-cache/--cache-dir``).
Data file: ``map.parquet`` (one row per point, `twolink.outputs.map_table`); figures
``outcome_map.png`` and ``metric_maps.png``; the report's sections come from
`twolink.outputs.map_report.map_sections`. The map's ``expect`` is checked against its
summary (``hop_count``, ``outcome_counts.hopped``, ``outcome_counts.invalid``, ``hop_extent.0.min``
...; ``outcome_counts`` has every outcome a point can have, `MAP_POINT_OUTCOMES`, zero or not).
A saved map is trusted only as far as its files agree (`check_saved_map`): the rows must be
the spec's grid, each a well-typed row, and the summary's metrics, counts and grid what the
rows give; the report's reproduce commands are made again from the rows, never read from
``summary.json``.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ...model.parameters import RobotParameters
from ...outputs.report import ReportParts, controller_rows, format_value, robot_rows, simulation_rows
from ..grid import MapSpec, map_of, varied_keys
from ..rundir import SPEC_FILE, SUMMARY_FILE, RunDirError, read_run_file
from ..spec import ExperimentSpec
from .base import BaseKind, Figures, KindResult, RunContext, normalize

__all__ = ["KIND", "MapKind", "MAP_METRICS", "check_saved_map"]

#: Top-level metrics of a map's summary.
MAP_METRICS = frozenset({"n_points", "keys", "outcome_counts", "reason_counts", "hop_count", "hop_extent",
                         "hop_band", "best", "paper_like"})
_SECTION_METRICS = frozenset({"keys", "hop_extent", "hop_band", "best", "paper_like", "reason_counts"})


#: Summary entries besides the metrics that follow from the rows and the spec (`map_parts`).
_DERIVED_EXTRA = ("point_kind", "grid", "units", "metric_units", "category_counts")


def _message(metrics: Mapping[str, Any]) -> str:
    return f"{metrics['n_points']} points, {metrics['hop_count']} hopped"


def _without_commands(tree: Any) -> Any:
    """``tree`` without its reproduce commands (``command`` entries), which are made again, not compared."""
    if isinstance(tree, Mapping):
        return {k: _without_commands(v) for k, v in tree.items() if k != "command"}
    if isinstance(tree, list):
        return [_without_commands(v) for v in tree]
    return tree


def _difference(saved: Any, expected: Any, path: str) -> str:
    """Where ``saved`` first differs from ``expected``: its dotted path below ``path``, and both
    values when they are plain ones."""
    if isinstance(saved, Mapping) and isinstance(expected, Mapping):
        for key in [*expected, *(k for k in saved if k not in expected)]:
            if key not in saved or key not in expected:
                return f"{path}.{key} is {'missing' if key not in saved else 'not expected'}"
            if saved[key] != expected[key]:
                return _difference(saved[key], expected[key], f"{path}.{key}")
    elif isinstance(saved, list) and isinstance(expected, list) and len(saved) == len(expected):
        for i, (a, b) in enumerate(zip(saved, expected)):
            if a != b:
                return _difference(a, b, f"{path}.{i}")
    if not isinstance(saved, (Mapping, list)) and not isinstance(expected, (Mapping, list)):
        return f"{path} is {format_value(saved)} but the rows give {format_value(expected)}"
    return f"{path} differs from what the rows give"


def check_saved_map(run_dir: Path, m: MapSpec, rows: Sequence[Mapping[str, Any]], axes: Sequence[Any],
                    summary: Mapping[str, Any]) -> dict[str, Any]:
    """The map's metrics made again from the saved rows, after checking that the run's files agree.

    ``map.parquet`` must hold the grid of ``spec.yaml`` (its axes, one row per point in grid
    order with the point's values, the columns of a map row, each row well typed:
    `twolink.experiment.points.row_problem`); ``summary.json``'s metrics (row count, keys,
    outcome and reason counts, hopping region, best points, the paper-like hop), its message,
    grid, units, category counts and point counts must be those the rows give. The returned
    metrics carry reproduce commands made from the rows (those in ``summary.json`` are not used).

    Raises
    ------
    RunDirError
        A file disagrees with another; the message names the file and what disagrees.
    """
    from ..map_run import map_parts
    from ..points import MAP_COLUMNS, row_problem

    table, where = run_dir / "map.parquet", run_dir / SUMMARY_FILE
    if [(k, list(v)) for k, v in axes] != [(k, list(v)) for k, v in m.axes]:
        raise RunDirError(f"{table}: its grid is not the grid of {SPEC_FILE}; the run directory's files "
                          "disagree (re-run the spec)")
    combos = list(itertools.product(*(v for _, v in m.axes)))
    if len(rows) != len(combos):
        raise RunDirError(f"{table}: {len(rows)} rows, but the grid of {SPEC_FILE} has {len(combos)} points; "
                          "the run directory's files disagree (re-run the spec)")
    columns = ["index", *m.keys, "outcome", "reason", "message", *MAP_COLUMNS]
    for i, (row, combo) in enumerate(zip(rows, combos)):
        if list(row) != columns:
            raise RunDirError(f"{table}: its columns are not those of a map of {', '.join(m.keys)}")
        if row["index"] != i or any(row[k] != v for k, v in zip(m.keys, combo)):
            raise RunDirError(f"{table}: row {i} is not point {i} of the grid of {SPEC_FILE} "
                              f"({', '.join(f'{k} = {format_value(v)}' for k, v in zip(m.keys, combo))})")
        problem = row_problem(row)
        if problem:
            raise RunDirError(f"{table}: row {i}: {problem}")
    stats = summary.get("points")
    if not isinstance(stats, Mapping):
        raise RunDirError(f"{where}: points: " + ("missing" if stats is None else "not a JSON object"))
    overrides = summary.get("overrides") or []
    for text in [m.file, *overrides]:  # they go into the reproduce commands: one printable line each
        if not text.isprintable():
            raise RunDirError(f"{where}: spec_path and overrides must be printable text on one line "
                              f"({text!r} is not)")
    metrics, extra = map_parts(m, rows, computed=0, cached=0, executor="", overrides=overrides)
    expected = normalize(_without_commands(metrics))
    saved = normalize(_without_commands(summary.get("metrics")))
    if saved != expected:
        raise RunDirError(f"{where}: {_difference(saved, expected, 'metrics')}: it does not follow from the "
                          "rows of map.parquet; the run directory's files disagree (re-run the spec)")
    for key in _DERIVED_EXTRA:
        if normalize(summary.get(key)) != normalize(extra[key]):
            raise RunDirError(f"{where}: {key} does not follow from the rows of map.parquet and {SPEC_FILE}; "
                              "the run directory's files disagree (re-run the spec)")
    counts = [stats.get(k) for k in ("total", "invalid", "computed", "cached")]
    if (not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts)
            or counts[:2] != [extra["points"]["total"], extra["points"]["invalid"]]
            or counts[0] != counts[1] + counts[2] + counts[3]):
        raise RunDirError(f"{where}: points does not follow from the rows of map.parquet (total "
                          f"{extra['points']['total']}, invalid {extra['points']['invalid']}, and computed + "
                          "cached the rest); the run directory's files disagree (re-run the spec)")
    if summary.get("message") != _message(metrics):
        raise RunDirError(f"{where}: message does not follow from the rows of map.parquet "
                          f"(they give {_message(metrics)!r})")
    return metrics


class MapKind(BaseKind):
    """A grid of points of another kind, with outcomes, reasons and metrics per point."""

    name = "map"
    shows_progress = True

    def check_spec(self, spec: ExperimentSpec, file: str) -> None:
        map_of(spec, file)

    def varied_keys(self, spec: ExperimentSpec, file: str) -> dict[str, str]:
        return varied_keys(spec, file)

    def metric_names(self, controller: str) -> frozenset[str]:
        return MAP_METRICS

    def run_label(self, controller: str) -> str:
        return "map"

    def run(self, spec: ExperimentSpec, dest: Path, ctx: RunContext) -> KindResult:
        from ...outputs.map_table import map_table, read_map_rows, write_map_table
        from ..grid import expand_grid, key_unit
        from ..map_run import current_execution, map_parts, run_grid
        from ..points import _INT_COLUMNS, MAP_COLUMNS, code_version

        m = map_of(spec, ctx.spec_path or "<spec>")
        ex = current_execution()
        tty = ctx.progress is not None and ctx.progress.enabled
        rows, computed, cached, executor = run_grid(m, expand_grid(m), ex, progress=tty)
        table = map_table(rows, m.axes, MAP_COLUMNS, {k: key_unit(k) for k in m.keys}, code_version(), _INT_COLUMNS)
        write_map_table(dest / "map.parquet", table)
        saved, _ = read_map_rows(dest / "map.parquet")  # metrics, figures and report from the rows as saved
        metrics, extra = map_parts(m, saved, computed=computed, cached=cached, executor=executor,
                                   overrides=ctx.overrides)
        return KindResult("completed", _message(metrics), metrics, spec.robot.to_parameters().as_dict(),
                          data={"rows": saved, "map": m, "metrics": metrics}, summary_extra=extra)

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> Any:
        from ...outputs.map_table import read_map_rows

        rows, axes = read_run_file(run_dir, "map.parquet", read_map_rows)
        spec = ExperimentSpec.model_validate(dict(spec_dict))
        spec_path = summary.get("spec_path")
        if spec_path is not None and not isinstance(spec_path, str):
            raise RunDirError(f"{run_dir / SUMMARY_FILE}: spec_path: not a string")
        m = map_of(spec, spec_path or "<spec>")
        return {"rows": rows, "map": m, "metrics": check_saved_map(run_dir, m, rows, axes, summary)}

    def figures(self, dest: Path, data: Any, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        from ..map_run import map_figures

        return map_figures(dest, data["rows"], data["map"])

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        from ...outputs.map_report import map_sections

        rows = [*controller_rows(summary, spec_dict), *robot_rows(summary, spec_dict), *simulation_rows(spec_dict)]
        # The metrics as the rows give them, with commands made from the rows (ordered as in summary.json).
        summary = {**summary, "metrics": normalize(data["metrics"])}
        comparison: tuple[str, list] = ("", [])
        pl = summary["metrics"].get("paper_like")
        if pl:
            where = ", ".join(f"{k} = {v}" for k, v in pl["values"].items())
            comparison = (f"Section 3.2, Figures 7-8 (hopping gait), for the map's hop most like the paper: "
                          f"point {pl['index']}, {where}",
                          [(s["statement"], s["measured"], s["verdict"], s["criterion"]) for s in pl["statements"]])
        return ReportParts(run_rows=rows, comparison=comparison, sections=map_sections(summary),
                           hidden_metrics=_SECTION_METRICS)

    def key_metrics(self, summary: Mapping[str, Any]) -> list[str]:
        return ["n_points", "hop_count", "outcome_counts"]


KIND = MapKind()
