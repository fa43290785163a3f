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
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ...model.parameters import RobotParameters
from ...outputs.report import ReportParts, controller_rows, robot_rows, simulation_rows
from ..grid import map_of, varied_keys
from ..rundir import read_run_file
from ..spec import ExperimentSpec
from .base import BaseKind, Figures, KindResult, RunContext

__all__ = ["KIND", "MapKind", "MAP_METRICS"]

#: Top-level metrics of a map's summary.
MAP_METRICS = frozenset({"n_points", "keys", "outcome_counts", "reason_counts", "hop_count", "hop_extent",
                         "hop_band", "best", "paper_like"})
_SECTION_METRICS = frozenset({"keys", "hop_extent", "hop_band", "best", "paper_like", "reason_counts"})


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
        return KindResult("completed", f"{len(saved)} points, {metrics['hop_count']} hopped", metrics,
                          spec.robot.to_parameters().as_dict(), data={"rows": saved, "map": m},
                          summary_extra=extra)

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> Any:
        from ...outputs.map_table import read_map_rows

        rows, _ = read_run_file(run_dir, "map.parquet", read_map_rows)
        spec = ExperimentSpec.model_validate(dict(spec_dict))
        return {"rows": rows, "map": map_of(spec, str(summary.get("spec_path") or "<spec>"))}

    def figures(self, dest: Path, data: Any, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        from ..map_run import map_figures

        return map_figures(dest, data["rows"], data["map"])

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        from ...outputs.map_report import map_sections

        rows = [*controller_rows(summary, spec_dict), *robot_rows(summary, spec_dict), *simulation_rows(spec_dict)]
        comparison: tuple[str, list] = ("", [])
        pl = (summary.get("metrics") or {}).get("paper_like")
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
