"""``twolink batch``: directories expand to *.yaml, runs continue past failures, the table shows
every spec and the exit code is non-zero when any spec failed."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from twolink.cli import main
from twolink.experiment.batch import FAILED, INVALID, PASSED, exit_code, expand_specs, run_batch
from twolink.outputs.dataset import read_json

SPEC = """\
name: {name}
initial: {{y: 0.2, theta1: 0.81, theta2: 1.02}}
controller: {{type: zero}}
simulation: {{t_final: 0.3}}
outputs: {{recording: false, report: false}}
expect:
  - {{metric: {metric}, max: {bound}}}
"""


def write_specs(tmp: Path) -> Path:
    specs = tmp / "specs"
    specs.mkdir()
    (specs / "a_pass.yaml").write_text(SPEC.format(name="passing", metric="t_end", bound=1.0))
    (specs / "b_fail.yaml").write_text(SPEC.format(name="failing", metric="max_foot_height", bound=0.05))
    (specs / "notes.txt").write_text("not a spec")
    return specs


def invoke(*args: object):  # noqa: ANN201
    return CliRunner().invoke(main, [str(a) for a in args])


def test_batch_reports_passing_and_failing_specs(tmp_path: Path) -> None:
    specs = write_specs(tmp_path)
    result = invoke("batch", specs, "--out-root", tmp_path / "reports")
    assert result.exit_code == 1, result.output
    lines = result.output.splitlines()
    assert lines[0].split() == ["spec", "status", "outcome", "key", "metrics", "expect", "wall"]
    row = {line.split()[0]: line for line in lines[2:4]}
    assert " passed " in row[str(specs / "a_pass.yaml")] and "1/1 pass" in row[str(specs / "a_pass.yaml")]
    assert " failed " in row[str(specs / "b_fail.yaml")] and "0/1 pass" in row[str(specs / "b_fail.yaml")]
    assert "2 spec(s): 1 passed, 1 failed:" in result.output
    assert f"{specs / 'b_fail.yaml'}: max_foot_height = 0.2, expected <= 0.05" in result.output
    for name in ("passing", "failing"):
        summary = read_json(tmp_path / "reports" / name / "summary.json")
        assert summary["spec_path"] == str(specs / f"{'a_pass' if name == 'passing' else 'b_fail'}.yaml")
    assert not read_json(tmp_path / "reports" / "failing" / "summary.json")["expectations_passed"]


def test_batch_continues_past_invalid_and_impossible_specs(tmp_path: Path) -> None:
    specs = write_specs(tmp_path)
    (specs / "c_invalid.yaml").write_text("name: broken\ninitial: {theta1: 0.8}\ncontroller: {type: zero}\n")
    (specs / "d_orbit.yaml").write_text(
        "name: impossible\ninitial: {equilibrium: true}\n"
        "controller: {type: regulator, orbit: {amplitude: 0.7}}\nsimulation: {t_final: 0.1}\n")
    rows = run_batch([specs, specs / "a_pass.yaml"], tmp_path / "reports")
    assert [Path(r.spec).name for r in rows] == ["a_pass.yaml", "b_fail.yaml", "c_invalid.yaml", "d_orbit.yaml"]
    assert [r.status for r in rows] == [PASSED, FAILED, INVALID, INVALID]
    assert "initial.theta2" in rows[2].errors[0]
    assert "controller.orbit.amplitude" in rows[3].errors[0]
    assert exit_code(rows) == 2
    assert sorted(p.name for p in (tmp_path / "reports").iterdir()) == ["failing", "passing"]


def test_batch_parallel_jobs_and_duplicate_names(tmp_path: Path) -> None:
    specs = tmp_path / "specs"
    specs.mkdir()
    for i in (1, 2):
        (specs / f"s{i}.yaml").write_text(SPEC.format(name="same", metric="t_end", bound=1.0))
    result = invoke("-q", "batch", specs, "--jobs", 2, "--out-root", tmp_path / "reports")
    assert result.exit_code == 0, result.output
    assert result.output == ""
    assert sorted(p.name for p in (tmp_path / "reports").iterdir()) == ["same", "same-2"]
    paths = {read_json(tmp_path / "reports" / d / "summary.json")["spec_path"] for d in ("same", "same-2")}
    assert paths == {str(specs / "s1.yaml"), str(specs / "s2.yaml")}


def test_expand_specs(tmp_path: Path) -> None:
    specs = write_specs(tmp_path)
    expanded = expand_specs([specs, specs / "b_fail.yaml", tmp_path / "missing.yaml"])
    assert [p.name for p in expanded] == ["a_pass.yaml", "b_fail.yaml", "missing.yaml"]
