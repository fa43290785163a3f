"""`--out` at a symbolic link, and batch's exit code: the most severe one `twolink run` would give."""

from __future__ import annotations

import json
import time
from pathlib import Path

from click.testing import CliRunner

from twolink.cli import main

DROP = """\
name: {name}
initial: {{y: 0.1, theta1: 0.81, theta2: 1.02}}
controller: {{type: zero}}
simulation: {{t_final: 0.2}}
outputs: {{recording: false, report: false}}
expect:
  - {{metric: max_foot_height, max: {bound}}}
"""


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def spec(tmp: Path, name: str = "drop", bound: float = 1.0) -> Path:
    path = tmp / f"{name}.yaml"
    path.write_text(DROP.format(name=name, bound=bound))
    return path


def one_line(result, expected: str, code: int = 2) -> None:
    assert result.exit_code == code, result.output
    assert result.stderr.splitlines() == [expected]
    assert "Traceback" not in result.output


# --------------------------------------------------------------------------- --out at a symlink


def test_out_at_a_symlink_to_a_run_directory_replaces_the_run_and_keeps_the_link(tmp_path: Path) -> None:
    path = spec(tmp_path)
    target = tmp_path / "runs" / "drop-1"
    assert invoke("run", path, "--out", target).exit_code == 0
    first = json.loads((target / "summary.json").read_text())["provenance"]
    time.sleep(1.1)  # the provenance timestamp has 1 s resolution, and a compiled drop takes milliseconds
    link = tmp_path / "latest"
    link.symlink_to(target, target_is_directory=True)
    result = invoke("run", path, "simulation.t_final=0.1", "--out", link)
    assert result.exit_code == 0, result.output
    assert link.is_symlink() and link.resolve() == target.resolve()
    summary = json.loads((target / "summary.json").read_text())
    assert summary["overrides"] == ["simulation.t_final=0.1"] and summary["provenance"] != first
    assert sorted(p.name for p in target.parent.iterdir()) == ["drop-1"]  # no staging or .old-* left


def test_out_at_a_relative_symlink_to_an_empty_directory(tmp_path: Path) -> None:
    path = spec(tmp_path)
    (tmp_path / "empty").mkdir()
    link = tmp_path / "link"
    link.symlink_to("empty")
    assert invoke("run", path, "--out", link).exit_code == 0
    assert link.is_symlink() and (tmp_path / "empty" / "summary.json").is_file()


def test_out_at_a_symlink_to_a_file_or_nowhere_or_another_directory(tmp_path: Path) -> None:
    path = spec(tmp_path)
    afile = tmp_path / "afile"
    afile.write_text("keep")
    to_file = tmp_path / "to-file"
    to_file.symlink_to(afile)
    result = invoke("run", path, "--out", to_file)  # refused by click's option check: a usage error
    assert result.exit_code == 2 and f"'{to_file}' is a file" in result.stderr and "Traceback" not in result.output
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "missing")
    one_line(invoke("run", path, "--out", dangling),
             f"twolink run: {dangling}: is a symbolic link to {tmp_path / 'missing'}, which does not exist")
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep")
    to_other = tmp_path / "to-notes"
    to_other.symlink_to(other)
    one_line(invoke("run", path, "--out", to_other),
             f"twolink run: {to_other}: exists and is not a twolink run directory (no summary.json); refusing to replace it")
    assert afile.read_text() == "keep" and (other / "mine.txt").read_text() == "keep"
    assert not (tmp_path / "missing").exists() and dangling.is_symlink()


# --------------------------------------------------------------------------- batch exit codes


def test_batch_exit_code_is_the_most_severe_run_exit_code(tmp_path: Path) -> None:
    passing, failing = spec(tmp_path, "passing"), spec(tmp_path, "failing", bound=0.05)
    invalid = tmp_path / "invalid.yaml"
    invalid.write_text("name: invalid\ninitial: {theta1: 0.8}\ncontroller: {type: zero}\n")
    out = tmp_path / "reports"
    codes = {name: invoke("run", p, "--out", out / name).exit_code
             for name, p in (("passing", passing), ("failing", failing), ("invalid", invalid))}
    assert codes == {"passing": 0, "failing": 1, "invalid": 2}
    for specs, code in [((passing,), 0), ((passing, failing), 1), ((passing, invalid), 2),
                        ((failing, invalid), 2), ((invalid,), 2)]:
        assert invoke("batch", *specs, "--out-root", out).exit_code == code, specs


def test_batch_with_an_unusable_output_directory_exits_2_like_run(tmp_path: Path) -> None:
    path = spec(tmp_path)
    out = tmp_path / "reports"
    (out / "drop").mkdir(parents=True)
    (out / "drop" / "mine.txt").write_text("keep")
    run = invoke("run", path, "--out", out / "drop")
    assert run.exit_code == 2 and "not a twolink run directory" in run.stderr
    result = invoke("batch", path, "--out-root", out)
    assert result.exit_code == 2, result.output
    assert "invalid" in result.stdout and "not a twolink run directory" in result.stdout
    assert (out / "drop" / "mine.txt").read_text() == "keep"
