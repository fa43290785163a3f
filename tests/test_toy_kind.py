"""A kind registered here, in the test (it ships nowhere), runs end to end through ``twolink run``,
``twolink batch``, ``twolink validate`` and ``twolink report`` with no edit outside this file.

The toy kind ``drop_energy`` computes the mechanical energy of the spec's initial state (Eq. 5's
masses at rest: sum of m g y), saves it to its own data file, runs the spec as one child
``simulate`` run without a report (as a kind made of points does), draws one figure from the
saved data and adds one section to the report.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
from click.testing import CliRunner

from helpers import point_kinematics
from twolink.cli import main
from twolink.experiment import registry
from twolink.experiment.kinds.base import BaseKind, Figures, KindResult, RunContext
from twolink.experiment.rundir import read_run_file
from twolink.experiment.spec import ExperimentSpec
from twolink.model.dynamics import energy
from twolink.model.parameters import RobotParameters
from twolink.outputs.dataset import read_json, write_json
from twolink.outputs.figures import save_figure
from twolink.outputs.report import ReportParts, robot_rows

SPEC = """\
name: toy
kind: drop_energy
initial: {y: 0.1, theta1: 0.81, theta2: 1.02}
controller: {type: zero}
simulation: {t_final: 0.2}
outputs: {recording: false}
expect:
  - {metric: outcome, equals: measured}
  - {metric: energy_initial, min: 0.0}
  - {metric: child_outcome, equals: completed}
"""


class DropEnergy(BaseKind):
    name = "drop_energy"
    outcomes = frozenset({"measured"})

    def metric_names(self, controller: str) -> frozenset[str]:
        return frozenset({"energy_initial", "child_outcome"})

    def run(self, spec: ExperimentSpec, dest: Path, ctx: RunContext) -> KindResult:
        p = spec.robot.to_parameters()
        e0 = energy(p, spec.initial.state())
        write_json(dest / "toy.json", {"energy_initial": e0})
        child = spec.model_copy(update={"kind": "simulate", "expect": []})
        (dest / "child").mkdir()
        summary = ctx.run_child(child, dest / "child", [*ctx.overrides, "kind=simulate"], report=False)
        metrics = {"energy_initial": e0, "child_outcome": summary["outcome"]}
        return KindResult("measured", "initial energy", metrics, p.as_dict(), data=read_json(dest / "toy.json"))

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> Any:
        return read_run_file(run_dir, "toy.json", read_json)

    def figures(self, dest: Path, data: Any, p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        fig, ax = plt.subplots()
        ax.bar(["E0"], [data["energy_initial"]])
        save_figure(fig, dest / "toy.png")
        return [("initial energy", "toy.png")]

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        return ReportParts(run_rows=robot_rows(summary, spec_dict),
                           sections=[("Toy", [f"E0 = {data['energy_initial']:.6f} J"])])

    def key_metrics(self, summary: Mapping[str, Any]) -> Sequence[str]:
        return ["energy_initial"]


@pytest.fixture
def toy_kind() -> Iterator[None]:
    registry.register("drop_energy", DropEnergy())
    try:
        yield
    finally:
        registry.unregister("drop_energy")


def invoke(*args: object):  # noqa: ANN201
    return CliRunner().invoke(main, [str(a) for a in args])


def expected_energy() -> float:
    p = RobotParameters()
    (foot, joint, tip), _ = point_kinematics(p, np.array([0.0, 0.1, 0.81, 1.02, 0, 0, 0, 0]))
    return p.g * (p.m1 * foot[1] + p.m2 * joint[1] + p.m3 * tip[1])


def test_toy_kind_runs_through_run_and_report(tmp_path: Path, toy_kind: None) -> None:
    spec = tmp_path / "toy.yaml"
    spec.write_text(SPEC)
    assert invoke("validate", spec).exit_code == 0
    out = tmp_path / "out"
    result = invoke("run", spec, "--out", out)
    assert result.exit_code == 0, result.output
    assert "toy: measured — initial energy" in result.output and "energy_initial" in result.output
    summary = read_json(out / "summary.json")
    assert summary["kind"] == "drop_energy" and summary["expectations_passed"]
    assert math.isclose(summary["metrics"]["energy_initial"], expected_energy(), rel_tol=1e-12)
    assert summary["metrics"]["child_outcome"] == "completed"
    assert (out / "child" / "summary.json").is_file() and not (out / "child" / "report.md").exists()
    assert read_json(out / "child" / "summary.json")["kind"] == "simulate"
    report = (out / "report.md").read_text()
    assert "## Toy" in report and f"E0 = {expected_energy():.6f} J" in report and "(toy.png)" in report
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "toy.yaml"]  # nothing left staged

    before = {p: (out / p).read_bytes() for p in ("report.md", "toy.png")}
    for name in before:
        (out / name).unlink()
    assert invoke("report", out).exit_code == 0
    assert {p: (out / p).read_bytes() for p in before} == before
    assert not (out / "child" / "report.md").exists()  # not one of the kind's child_runs: left alone


@pytest.mark.parametrize("jobs", [1, 2])
def test_toy_kind_runs_through_batch(tmp_path: Path, toy_kind: None, jobs: int) -> None:
    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "toy.yaml").write_text(SPEC)
    (specs / "wrong.yaml").write_text(SPEC.replace("name: toy", "name: wrong").replace("min: 0.0", "max: 0.0"))
    result = invoke("batch", specs, "--out-root", tmp_path / "reports", "--jobs", jobs)
    assert result.exit_code == 1, result.output
    assert "2 spec(s): 1 passed, 1 failed:" in result.output
    assert f"energy_initial {expected_energy():.4g}" in result.output
    assert json.loads((tmp_path / "reports" / "toy" / "summary.json").read_text())["outcome"] == "measured"


def test_toy_kind_expectations_are_checked_against_the_kind(tmp_path: Path, toy_kind: None) -> None:
    spec = tmp_path / "toy.yaml"
    spec.write_text(SPEC.replace("child_outcome", "child_outcomes"))
    result = invoke("validate", spec)
    assert result.exit_code == 2
    assert "expect[2].metric: 'child_outcomes' is not a metric of a drop_energy; did you mean 'child_outcome'?" in result.stderr
    spec.write_text(SPEC.replace("equals: measured", "equals: hopped"))
    assert "is not an outcome of a drop_energy run" in invoke("validate", spec).stderr


def test_unregistered_kind_is_a_spec_error(tmp_path: Path) -> None:
    spec = tmp_path / "toy.yaml"
    spec.write_text(SPEC)
    result = invoke("validate", spec)
    assert result.exit_code == 2
    shipped = [repr(n) for n in registry.kind_names()]  # every shipped kind, in registration order
    assert shipped[:3] == ["'simulate'", "'orbit_forces'", "'sweep'"]
    listed = f"{', '.join(shipped[:-1])} or {shipped[-1]}"
    assert f"kind: must be one of {listed} (got 'drop_energy')" in result.stderr
