"""Sweeps that do not draw (issue 9, item 3): a point computes its metrics; its figures,
recording and dataset are written only when asked (``outputs.points: full``, or
``twolink run SPEC --point N`` for one point in its own directory)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from click.testing import CliRunner

from helpers import SWEEP_SPEC
from twolink.cli import main


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def test_a_sweep_without_outputs_writes_no_figures(tmp_path: Path) -> None:
    (tmp_path / "sweep.yaml").write_text(SWEEP_SPEC.replace("outputs: {recording: false}", "outputs: {}"))
    result = CliRunner().invoke(main, ["run", str(tmp_path / "sweep.yaml"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    points = [f for f in _files(tmp_path / "out") if f.startswith("points")]
    assert sorted(points) == ["points/0-2/.twolink-run.json", "points/0-2/spec.yaml", "points/0-2/summary.json",
                              "points/1-4/.twolink-run.json", "points/1-4/spec.yaml", "points/1-4/summary.json"]
    assert json.loads((tmp_path / "out" / "points" / "1-4" / "summary.json").read_text())["metrics"]["t_end"] > 0
    assert {"sweep.png", "report.md", "sweep.json"} <= _files(tmp_path / "out")  # the sweep's own figure and table
    # twolink report re-renders the sweep, and skips points that have no report
    assert CliRunner().invoke(main, ["report", str(tmp_path / "out")]).exit_code == 0


def test_outputs_points_full_writes_each_points_outputs(tmp_path: Path) -> None:
    (tmp_path / "sweep.yaml").write_text(SWEEP_SPEC.replace("outputs: {recording: false}",
                                                            "outputs: {recording: false, points: full}"))
    result = CliRunner().invoke(main, ["run", str(tmp_path / "sweep.yaml"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    point = _files(tmp_path / "out" / "points" / "0-2")
    assert {"trajectory.parquet", "events.json", "report.md", "configuration.png", "frames.png"} <= point
    assert "recording.rrd" not in point
    assert "[points/0-2](points/0-2/report.md)" in (tmp_path / "out" / "report.md").read_text()


def test_run_point_re_runs_one_point_into_its_own_directory(tmp_path: Path) -> None:
    (tmp_path / "sweep.yaml").write_text(SWEEP_SPEC)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        result = CliRunner().invoke(main, ["run", "sweep.yaml", "--point", "1"])
        bad = CliRunner().invoke(main, ["run", "sweep.yaml", "--point", "2"])
    finally:
        os.chdir(cwd)
    assert result.exit_code == 0, result.output
    out = tmp_path / "runs" / "masses-point-1"
    assert {"trajectory.parquet", "events.json", "report.md", "frames.png", "summary.json"} <= _files(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["kind"] == "simulate" and summary["robot"]["m1"] == 4.0
    assert summary["overrides"] == ["robot.m1=4.0"]
    assert bad.exit_code == 2 and "--point 2: the sweep has 2 points, 0 to 1" in bad.output
    assert "Traceback" not in bad.output


def test_the_sweep_progress_names_points_done_and_time_left(monkeypatch) -> None:
    from twolink.experiment.kinds import sweep

    clock = iter([100.0, 130.0])
    monkeypatch.setattr(sweep.time, "monotonic", lambda: next(clock))
    started = sweep.time.monotonic()
    assert sweep._time_left(started, 0, 10) == ""
    assert sweep._time_left(started, 3, 10) == ", ~70 s left"  # 10 s a point, 7 to go


def test_a_sweeps_one_line_summary_counts_only_outcomes_that_occurred() -> None:
    from twolink.experiment.runner import key_metrics

    summary = {"kind": "sweep", "metrics": {"n_points": 3, "outcome_counts": {"hopped": 2, "fell": 0, "slid": 1}}}
    assert key_metrics(summary) == {"n_points": 3, "outcome_counts": {"hopped": 2, "slid": 1}}
