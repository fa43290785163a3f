"""A broken run is not a success (issue 8, items 2-3): integration_failed, budget_exceeded and
chattering exit 1 and fail in ``batch`` unless the spec's ``expect`` names the outcome."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from helpers import DROP_SPEC
from twolink.cli import main
from twolink.experiment.kinds import simulate as simulate_kind
from twolink.sim.hybrid import simulate as real_simulate

DROP = DROP_SPEC


def _broken(outcome: str):
    """The real simulator, with the trajectory's outcome replaced (as if the integrator had broken)."""

    def fake(*args, **kwargs):
        traj = real_simulate(*args, **kwargs)
        return dataclasses.replace(traj, outcome=outcome, message=f"{outcome} at t = {traj.t[-1]:g} s")

    return fake


@pytest.mark.parametrize("outcome", ["integration_failed", "budget_exceeded", "chattering"])
def test_a_broken_outcome_exits_1_and_says_why(tmp_path: Path, monkeypatch, outcome: str) -> None:
    monkeypatch.setattr(simulate_kind, "simulate", _broken(outcome))
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert f"FAILED: outcome {outcome}: " in result.output and "Traceback" not in result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == outcome and summary["outcome_failure"].startswith(f"outcome {outcome}")
    assert "**This run failed**" in (out / "report.md").read_text()
    if outcome == "budget_exceeded":
        assert "partial trajectory (to t = 0.3 s of t_final = 0.3 s) was written" in summary["outcome_failure"]
        assert (out / "trajectory.parquet").is_file()

    quiet = CliRunner().invoke(main, ["-q", "run", str(spec), "--out", str(out)])
    assert quiet.exit_code == 1 and quiet.output.strip().startswith(f"{spec}: run failed: outcome {outcome}")


def test_an_expected_broken_outcome_passes(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(simulate_kind, "simulate", _broken("integration_failed"))
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP + "expect:\n  - {metric: outcome, equals: integration_failed}\n")
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "FAILED" not in result.output
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["outcome_failure"] is None


def test_batch_marks_a_broken_run_failed(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(simulate_kind, "simulate", _broken("integration_failed"))
    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "drop.yaml").write_text(DROP)
    result = CliRunner().invoke(main, ["batch", str(tmp_path / "specs"), "--out-root", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert "failed" in result.output and "outcome integration_failed: the integrator could not continue" in result.output


RUNAWAY = """\
name: runaway
initial: {y: 0.5, theta1: 0.3, theta2: 2.5}
controller: {type: constant, torque: 1.0e6}
simulation: {t_final: 2.0, max_rhs_evals: 30000}
outputs: {recording: false}
"""


def test_a_real_budget_exceeded_run_writes_and_reports_its_partial_trajectory(tmp_path: Path) -> None:
    """The issue's runaway torque with a small work budget: exit 1, the partial trajectory saved."""
    import pyarrow.parquet as pq

    spec = tmp_path / "runaway.yaml"
    spec.write_text(RUNAWAY)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert "runaway: budget_exceeded — work budget exceeded at t = " in result.output
    summary = json.loads((out / "summary.json").read_text())
    t = pq.read_table(out / "trajectory.parquet")["t"].to_numpy()
    assert 0.0 < t[-1] < 2.0 and summary["metrics"]["t_end"] == pytest.approx(t[-1])
    assert "the partial trajectory (to t = " in summary["outcome_failure"]
    assert "**This run failed**" in (out / "report.md").read_text()
    batch = CliRunner().invoke(main, ["batch", str(spec), "--out-root", str(tmp_path / "batch")])
    assert batch.exit_code == 1 and " failed " in batch.output


def test_library_warnings_are_listed_in_the_report() -> None:
    """Warnings caught during a run (summary.json's ``warnings``) are one line each in report.md."""
    from twolink.outputs.report import render_report

    summary = {"name": "drop", "kind": "simulate", "controller": "zero", "outcome": "fell", "metrics": {},
               "warnings": [{"source": "scipy", "category": "UserWarning",
                             "message": "At least one element of `rtol` is too small."}]}
    text = render_report(summary, {"name": "drop", "kind": "simulate", "controller": {"type": "zero"}}, [], [])
    assert ("Library warnings during the run (1, also in `summary.json`):\n\n"
            "- scipy: UserWarning: At least one element of `rtol` is too small.\n") in text
    assert "Library warnings" not in render_report({**summary, "warnings": []}, {"name": "drop"}, [], [])
