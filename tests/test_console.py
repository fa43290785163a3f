"""The ``twolink`` console script (`twolink.cli.console`): what it adds to `twolink.cli.main`."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import twolink.cli as cli

ROOT = Path(__file__).resolve().parents[1]


def test_the_console_script_is_console() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"twolink": "twolink.cli:console"}


@pytest.mark.parametrize("given, expected", [
    ({}, {"OPENBLAS_NUM_THREADS": "1"}),
    ({"OPENBLAS_NUM_THREADS": "2"}, {"OPENBLAS_NUM_THREADS": "2"}),
    ({"OMP_NUM_THREADS": "4"}, {"OMP_NUM_THREADS": "4"}),  # OpenBLAS reads it: the user's choice
])
def test_blas_is_single_threaded_unless_the_user_says_otherwise(given: dict, expected: dict) -> None:
    environ = dict(given)
    cli.single_threaded_blas(environ)
    assert environ == expected


def test_console_runs_main_and_freezes_what_is_left_for_the_exit(monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture) -> None:
    frozen = []
    monkeypatch.setattr(cli.gc, "freeze", lambda: frozen.append(True))
    monkeypatch.setattr(sys, "argv", ["twolink", "--version"])
    monkeypatch.setattr(os, "environ", {})
    with pytest.raises(SystemExit) as stop:
        cli.console()
    assert stop.value.code == 0 and frozen == [True]
    assert os.environ == {"OPENBLAS_NUM_THREADS": "1"}
    assert capsys.readouterr().out.strip() == f"twolink, version {cli.__version__}"


def test_the_console_keeps_mains_exit_codes_and_messages(tmp_path: Path) -> None:
    """In a process of its own, as the script runs: a bad spec is exit 2 with its one-line
    message (no traceback), and a run's outputs and stdout are complete after the frozen exit."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: simulate\nrobot: {m1: -1}\n")
    console = [sys.executable, "-c", "from twolink.cli import console; console()"]
    out = subprocess.run([*console, "validate", str(bad)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr and str(bad) in out.stderr, out.stderr
    env = {k: v for k, v in os.environ.items() if k not in cli.BLAS_THREAD_VARIABLES}
    run = subprocess.run([*console, "run", "experiments/hop.yaml", "--out", str(tmp_path / "hop")], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "hopped" in run.stdout
    assert {p.name for p in (tmp_path / "hop").iterdir()} >= {"report.md", "summary.json", "recording.rrd",
                                                              "configuration.png", "trajectory.parquet"}
