"""Robustness of the command line against interrupts, damaged runs and impossible specs."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from click.testing import CliRunner

from twolink.cli import main
from twolink.experiment.rundir import staging as _staging

DROP = """\
name: drop
initial: {y: 0.1, theta1: 0.81, theta2: 1.02}
controller: {type: zero}
simulation: {t_final: 0.2}
outputs: {recording: false}
"""


def invoke(*args) -> object:
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_during_a_run_removes_the_staging_dir_and_keeps_the_old_result(tmp_path: Path, sig) -> None:
    out = tmp_path / "run"
    with _staging(out) as tmp:  # a previous run (with its run record: twolink's to replace)
        (tmp / "summary.json").write_text("{}")
    with pytest.raises(KeyboardInterrupt):
        with _staging(out) as tmp:
            (tmp / "report.md").write_text("half")
            os.kill(os.getpid(), sig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert (out / "summary.json").read_text() == "{}"


def test_an_interrupt_swallowed_inside_the_run_still_aborts(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        with _staging(out) as tmp:
            try:  # what matplotlib does to an exception raised in some of its callbacks
                os.kill(os.getpid(), signal.SIGINT)
            except KeyboardInterrupt:
                pass
            (tmp / "summary.json").write_text("{}")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_validate_runs_the_build_checks(tmp_path: Path) -> None:
    spec = tmp_path / "hop.yaml"
    spec.write_text("name: h\ninitial: {equilibrium: true}\ncontroller: {type: hop, phi: pi/2}\n")
    result = invoke("validate", spec)
    assert result.exit_code == 2
    assert f"{spec}: controller.phi:" in result.stderr and "below the ground" in result.stderr


def test_unwritable_output_path_is_a_user_error(tmp_path: Path) -> None:
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP)
    blocker = tmp_path / "afile"
    blocker.write_text("")
    result = invoke("run", spec, "--out", blocker / "sub")
    assert result.exit_code == 2
    assert "cannot create the output directory" in result.stderr and "Traceback" not in result.output


def test_report_on_a_damaged_run_names_the_file(tmp_path: Path) -> None:
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP)
    run = tmp_path / "run"
    assert invoke("run", spec, "--out", run).exit_code == 0
    (run / "events.json").write_text("[1, 2")
    result = invoke("report", run)
    assert result.exit_code == 2 and f"{run / 'events.json'}: cannot be read" in result.stderr
    (run / "trajectory.parquet").unlink()
    (run / "events.json").write_text("[]")
    result = invoke("report", run)
    assert result.exit_code == 2 and "trajectory.parquet: missing" in result.stderr


def test_nested_aliases_do_not_blow_up_validation(tmp_path: Path) -> None:
    lines = ["a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 12)]
    spec = tmp_path / "lol.yaml"
    spec.write_text("\n".join(lines) + "\nname: lol\n")
    result = invoke("validate", spec)  # 9^12 leaves if expanded; must answer at once
    assert result.exit_code == 2
    assert f"{spec}: a11: holds 357,449,882,108 values (aliases expanded); a spec may hold at most" in result.stderr


def test_a_repeated_override_is_blamed_on_the_last_one(tmp_path: Path) -> None:
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP)
    result = invoke("show", spec, "robot.m1=3", "robot.m1=-1")
    assert result.exit_code == 2 and "(from override 'robot.m1=-1')" in result.stderr
