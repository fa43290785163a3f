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
    assert lines[0].split() == ["spec", "status", "outcome", "key", "metrics", "expect", "output", "wall"]
    row = {line.split()[0]: line for line in lines[2:4]}
    assert f" {tmp_path / 'reports' / 'passing'} " in row[str(specs / "a_pass.yaml")]  # where each run went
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


def test_batch_reports_a_name_used_twice(tmp_path: Path) -> None:
    specs = tmp_path / "specs"
    specs.mkdir()
    for i in (1, 2):
        (specs / f"s{i}.yaml").write_text(SPEC.format(name="same", metric="t_end", bound=1.0))
    result = invoke("batch", specs, "--out-root", tmp_path / "out")
    assert result.exit_code == 0, result.output
    assert (f"{specs / 's2.yaml'}: name 'same' is also the name of {specs / 's1.yaml'}; "
            f"written to {tmp_path / 'out' / 'same-2'} instead") in result.output


def test_batch_compare_with_reference_runs(tmp_path: Path) -> None:
    """--compare: outcome and metrics against <DIR>/<name>/summary.json within rtol 1e-6, atol 1e-9."""
    import json

    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "a.yaml").write_text(SPEC.format(name="passing", metric="t_end", bound=1.0))
    assert invoke("batch", specs, "--out-root", tmp_path / "ref").exit_code == 0
    same = invoke("batch", specs, "--out-root", tmp_path / "fresh", "--compare", tmp_path / "ref")
    assert same.exit_code == 0 and "1/1 pass, ref ok" in same.output, same.output

    ref_file = tmp_path / "ref" / "passing" / "summary.json"
    ref = json.loads(ref_file.read_text())
    x = ref["metrics"]["x_final"]
    ref["metrics"]["x_final"] = x + 1e-9 + 1e-6 * abs(x) * 0.5  # inside the tolerance
    ref_file.write_text(json.dumps(ref))
    assert invoke("batch", specs, "--out-root", tmp_path / "fresh", "--compare", tmp_path / "ref").exit_code == 0
    ref["metrics"]["x_final"] = x + 1e-9 + 3e-6 * abs(x) + 1e-12  # outside
    ref["metrics"]["max_foot_height"] = None
    ref_file.write_text(json.dumps(ref))
    differs = invoke("batch", specs, "--out-root", tmp_path / "fresh", "--compare", tmp_path / "ref")
    assert differs.exit_code == 1 and "ref differs" in differs.output
    assert f"{specs / 'a.yaml'}: compare with {ref_file}: metrics.x_final: " in differs.output
    assert "rtol 1e-06, atol 1e-09" in differs.output and "metrics.max_foot_height: " in differs.output

    missing = invoke("batch", specs, "--out-root", tmp_path / "fresh", "--compare", tmp_path / "specs")
    assert missing.exit_code == 1 and "compare: no reference" in missing.output
    itself = invoke("batch", specs, "--out-root", tmp_path / "ref", "--compare", tmp_path / "ref")
    assert itself.exit_code == 2 and "is the --out-root" in itself.output


def test_batch_shows_progress_on_a_terminal(tmp_path: Path, monkeypatch) -> None:
    """On a terminal: specs done / total and the time left (click's progress bar); never in a pipe."""
    import io

    from twolink import cli

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    terminal = Terminal()
    monkeypatch.setattr(cli, "_progress_stream", lambda: terminal)
    specs = write_specs(tmp_path)
    result = invoke("batch", specs, "--out-root", tmp_path / "out")
    assert result.exit_code == 1
    shown = terminal.getvalue()
    assert "twolink batch" in shown and "0/2" in shown and "1/2" in shown and "2/2" in shown
    assert f"{specs / 'a_pass.yaml'}: passed" in shown  # (the time left appears once a spec took >= 1 s)
    assert "twolink batch" not in result.output  # the table's stdout is not mixed with the bar

    monkeypatch.setattr(cli, "_progress_stream", lambda: None)  # a pipe: no bar at all
    assert "0/2" not in invoke("batch", specs, "--out-root", tmp_path / "out").output
