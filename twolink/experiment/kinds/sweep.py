"""``kind: sweep``: one simulate run per value of one spec key, and a table and figure over them.

Each point is the spec with ``sweep.parameter`` set to one value (`sweep_points`), run as a
child run into ``points/<i>-<value>/`` without expectations and, unless ``outputs.points:
full``, without dataset, recording or report (its spec.yaml and summary.json only: a sweep
computes metrics and does not draw); `sweep_point_run` is one point with all its outputs; a point whose spec cannot be
built (`BuildError`) is a ``build_error`` row with an ``error.txt`` and the sweep goes on.
Data files: ``sweep.json`` and ``sweep.csv`` (one row per point). The sweep's own ``expect``
is checked against its summary (``outcome_counts.hopped``, ``points.3.outcome`` ...).
The outputs' pyarrow and matplotlib users are imported where used (not by ``twolink validate``).
"""

from __future__ import annotations

import copy
import csv
import io
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ...model.parameters import RobotParameters
from ...outputs.report import (
    METRIC_UNITS,
    ReportParts,
    SweptValue,
    controller_rows,
    format_value,
    robot_rows,
    simulation_rows,
    spec_key_unit,
    sweep_rows,
    sweep_section,
)
from ..build import BuildError
from ..metrics import SWEEP_METRICS, SWEEP_POINT_OUTCOMES
from ..overrides import OverrideError, apply_override, yaml_scalar
from ..problems import Problem, SpecError, describe, pydantic_problems
from ..rundir import SUMMARY_FILE, RunDirError, child_run_dir, raise_if_interrupted, read_run_file
from ..spec import ExperimentSpec
from .base import BaseKind, Figures, KindResult, RunContext, normalize

__all__ = ["KIND", "SweepKind", "sweep_figures", "SWEEP_COLUMNS", "sweep_point_run", "sweep_points", "point_override"]

#: Point metrics copied into each row of ``sweep.json`` / ``sweep.csv`` (None when absent).
SWEEP_COLUMNS = ("reason", "takeoff_time", "advance", "n", "landing_error_theta1", "landing_error_theta2",
                 "slide_count", "distance_per_cycle", "max_tracking_error_theta1", "x_final",
                 "energy_final", "t_end")


def _slug(value: Any) -> str:
    text = format_value(value) if not isinstance(value, str) else value
    text = "".join(c if c.isalnum() or c in ".-_" else "_" for c in text.replace(", ", ","))
    return text.strip("_")[:40] or "value"


def _sweep_metric(ctype: str, rows: Sequence[Mapping[str, Any]]) -> str:
    prefs = {"hop": ["advance", "takeoff_time"], "regulator": ["distance_per_cycle", "slide_count"]}
    for name in [*prefs.get(ctype, []), "x_final", "energy_final"]:
        if any(r.get(name) is not None for r in rows):
            return name
    return "t_end"


def sweep_figures(dest: Path, sweep: Mapping[str, Any]) -> Figures:
    """Outcome and a key metric versus the swept value, into ``dest``."""
    from ...outputs.figures import save_figure, sweep_figure

    rows = sweep["rows"]
    parameter = sweep["parameter"]
    values = [r["value"] for r in rows]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    xs = values if numeric else [r["index"] for r in rows]
    unit = spec_key_unit(parameter)
    label = (f"{parameter} [{unit}]" if unit else parameter) if numeric else f"point index ({parameter})"
    metric = _sweep_metric(sweep.get("controller", ""), rows)
    unit = METRIC_UNITS.get(metric, "")
    fig = sweep_figure(xs, [r["outcome"] for r in rows], [r.get(metric) for r in rows],
                       parameter_label=label, metric_label=f"{metric} [{unit}]" if unit else metric,
                       title=f"Sweep of {parameter}")
    save_figure(fig, dest / "sweep.png")
    return [(f"Outcome and {metric} of each point versus {label}", "sweep.png")]


def _write_sweep_table(dest: Path, sweep: Mapping[str, Any]) -> None:
    from ...outputs.dataset import write_json

    write_json(dest / "sweep.json", sweep)
    rows = sweep["rows"]
    header = ["index", "value", "outcome", *SWEEP_COLUMNS, "message", "dir"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow(["" if r.get(k) is None else json.dumps(r[k]) if isinstance(r.get(k), (list, dict))
                    else r[k] for k in header])
    (dest / "sweep.csv").write_text(buf.getvalue(), encoding="utf-8")


def _mark_swept(tree: Mapping[str, Any], parameter: str) -> dict[str, Any]:
    """A copy of ``tree`` with the value at the dotted ``parameter`` replaced by a `SweptValue`
    (for a ``robot.*`` key also in the summary's ``robot``)."""
    out = copy.deepcopy(dict(tree))
    node: Any = out
    parts = parameter.split(".")
    for part in parts[:-1]:
        node = node.get(part) if isinstance(node, dict) else None
    if isinstance(node, dict) and parts[-1] in node:
        node[parts[-1]] = SweptValue("swept (see the sweep row)")
    if parameter.startswith("robot.") and isinstance(out.get("robot"), dict) and parts[-1] in out["robot"]:
        out["robot"][parts[-1]] = SweptValue("swept (see the sweep row)")
    return out


def sweep_points(spec: ExperimentSpec, file: str = "<spec>") -> list[ExperimentSpec]:
    """The specs of a sweep: one per value, with ``kind: simulate`` and no ``sweep``.

    Each point is the resolved spec with ``sweep.parameter`` set to the value (as by
    `apply_override`); names are unchanged.

    Raises
    ------
    ValueError
        If ``spec`` is not a sweep.
    SpecError
        If some value makes an invalid spec (key path ``sweep.values[i]``).
    """
    if spec.kind != "sweep" or spec.sweep is None:
        raise ValueError("not a sweep spec")
    base = spec.resolved_dict()
    base["kind"] = "simulate"
    base["sweep"] = None
    points: list[ExperimentSpec] = []
    problems: list[Problem] = []
    parameter = spec.sweep.parameter
    for i, value in enumerate(spec.sweep.values):
        try:
            points.append(ExperimentSpec.model_validate(apply_override(base, parameter, value)))
        except OverrideError as exc:
            problems.append(Problem(file, f"sweep.values[{i}]", str(exc)))
        except ValidationError as exc:
            for p in pydantic_problems(exc, file):
                where = f"{p.key_path}: " if p.key_path else ""
                problems.append(Problem(
                    file, f"sweep.values[{i}]",
                    f"with {parameter} = {describe(value)}: {where}{p.message}",
                ))
    if problems:
        raise SpecError(problems)
    return points


def _time_left(started: float, done: int, total: int) -> str:
    """``, ~N s left`` from the mean time of the points done so far ("" before the first)."""
    if done == 0:
        return ""
    left = (time.monotonic() - started) / done * (total - done)
    return f", ~{left:.0f} s left" if left < 120 else f", ~{left / 60:.0f} min left"


def _point_spec(point: ExperimentSpec, full: bool) -> ExperimentSpec:
    """A sweep point as run inside the sweep: no expectations, and (unless ``outputs.points:
    full``) no dataset, recording or report: its spec.yaml and summary.json only."""
    update: dict[str, Any] = {"expect": []}
    if not full:
        update["outputs"] = point.outputs.model_copy(update={"dataset": False, "recording": False, "report": False})
    return point.model_copy(update=update)


def point_override(spec: ExperimentSpec, index: int) -> str:
    """The override ``<parameter>=<value>`` that makes point ``index`` of the sweep ``spec``."""
    return f"{spec.sweep.parameter}={yaml_scalar(normalize(spec.sweep.values[index]))}"


def sweep_point_run(spec: ExperimentSpec, index: int, file: str) -> tuple[ExperimentSpec, str]:
    """Point ``index`` of the sweep ``spec`` as a run of its own, with every output the sweep's
    ``outputs`` ask for (``twolink run SPEC --point N``), and the override that makes it.

    Raises
    ------
    SpecError
        ``spec`` is not a sweep, or has no point ``index``.
    """
    if spec.kind != "sweep" or spec.sweep is None:
        raise SpecError([Problem(file, "kind", f"--point needs a sweep spec (this one is kind {spec.kind})")])
    n = len(spec.sweep.values)
    if not 0 <= index < n:
        raise SpecError([Problem(file, "sweep.values", f"--point {index}: the sweep has {n} points, 0 to {n - 1}")])
    point = sweep_points(spec, file)[index].model_copy(update={"expect": []})
    return point, point_override(spec, index)


class SweepKind(BaseKind):
    """A one-parameter sweep of simulate runs."""

    name = "sweep"
    shows_progress = True

    def check_spec(self, spec: ExperimentSpec, file: str) -> None:
        sweep_points(spec, file)  # every value must make a valid point spec

    def varied_keys(self, spec: ExperimentSpec, file: str) -> dict[str, str]:
        return {spec.sweep.parameter: "sweep.values"}

    def metric_names(self, controller: str) -> frozenset[str]:
        return SWEEP_METRICS

    def run(self, spec: ExperimentSpec, dest: Path, ctx: RunContext) -> KindResult:
        points = sweep_points(spec, ctx.spec_path or "<spec>")
        full = spec.outputs.points == "full"
        started = time.monotonic()
        progress = ctx.progress
        rows = []
        counts: dict[str, int] = {}
        for i, point in enumerate(points):
            raise_if_interrupted()
            value = spec.sweep.values[i]
            rel = f"points/{i}-{_slug(value)}"
            pdir = dest / rel
            pdir.mkdir(parents=True)
            point = _point_spec(point, full)
            if progress is not None:
                progress.restart(f"{spec.name} [{i + 1}/{len(points)}{_time_left(started, i, len(points))}] "
                                 f"{spec.sweep.parameter}={format_value(value)}", point.simulation.t_final)
            row: dict[str, Any] = {"index": i, "value": value}
            try:
                psum = ctx.run_child(point, pdir, [*ctx.overrides, point_override(spec, i)], report=full)
            except BuildError as err:
                (pdir / "error.txt").write_text(f"{err.key}: {err.message}\n", encoding="utf-8")
                row.update({"outcome": "build_error", "message": f"{err.key}: {err.message}"})
                row.update({k: None for k in SWEEP_COLUMNS})
            else:
                row["outcome"] = psum["outcome"]
                row.update({k: psum["metrics"].get(k) for k in SWEEP_COLUMNS})
                row["message"] = psum["message"]
            row["dir"] = rel
            counts[row["outcome"]] = counts.get(row["outcome"], 0) + 1
            rows.append(row)
        sweep = normalize({"parameter": spec.sweep.parameter, "controller": spec.controller.type, "rows": rows})
        _write_sweep_table(dest, sweep)
        shown = [k for k in SWEEP_COLUMNS if k != "t_end" and any(r.get(k) is not None for r in rows)][:6]
        metrics = {
            "parameter": spec.sweep.parameter,
            "n_points": len(rows),
            "point_columns": shown,
            "outcome_counts": {o: counts.get(o, 0)
                               for o in sorted(SWEEP_POINT_OUTCOMES | set(counts))},
            "values_by_outcome": {o: [row["value"] for row in rows if row["outcome"] == o] for o in sorted(counts)},
            "points": [{k: r.get(k) for k in ("index", "value", "outcome", *shown, "dir")} for r in rows],
        }
        from ...outputs.dataset import read_json

        return KindResult("completed", f"{len(rows)} points of {spec.sweep.parameter}", metrics,
                          spec.robot.to_parameters().as_dict(), data=read_json(dest / "sweep.json"))

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> Any:
        from ...outputs.dataset import read_json

        sweep = read_run_file(run_dir, "sweep.json", read_json)
        rows = sweep.get("rows") if isinstance(sweep, Mapping) else None
        if not isinstance(rows, list) or not all(isinstance(r, Mapping) for r in rows):
            raise RunDirError(f"{run_dir / 'sweep.json'}: rows: not a list of JSON objects")
        for row in rows:  # each names a child run directory: a plain path inside the run, or refused
            child_run_dir(run_dir, row.get("dir"), "sweep.json")
        points = (summary.get("metrics") or {}).get("points")
        for point in points if isinstance(points, list) else []:  # the report links these
            if isinstance(point, Mapping):
                child_run_dir(run_dir, point.get("dir"), SUMMARY_FILE)
        return sweep

    def child_runs(self, run_dir: Path, data: Any) -> list[Path]:
        return [child_run_dir(run_dir, row["dir"], "sweep.json") for row in data["rows"]]

    def figures(self, dest: Path, data: Any, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        return sweep_figures(dest, data)

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        # The swept key's value in the spec is only the base the points override: show it as swept.
        parameter = str((spec_dict.get("sweep") or {}).get("parameter", ""))
        shown_spec, shown_summary = _mark_swept(spec_dict, parameter), _mark_swept(summary, parameter)
        rows = [*controller_rows(shown_summary, shown_spec), *robot_rows(shown_summary, shown_spec),
                *simulation_rows(shown_spec), *sweep_rows(spec_dict)]
        outputs = spec_dict.get("outputs") or {}
        with_reports = bool(outputs.get("report", True)) and outputs.get("points", "metrics") == "full"
        return ReportParts(run_rows=rows, sections=[("Sweep points", sweep_section(summary.get("metrics") or {},
                                                                                   with_reports))],
                           hidden_metrics=frozenset({"points", "point_columns"}))

    def key_metrics(self, summary: Mapping[str, Any]) -> Sequence[str]:
        return ["n_points", "outcome_counts"]


KIND = SweepKind()
