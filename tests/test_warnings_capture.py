"""Library warnings during a run are one readable line on the terminal and a record in summary.json."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.integrate import solve_ivp

import twolink.experiment.kinds.simulate as simulate_kind
from twolink.cli import main
from twolink.experiment.warnings_capture import capture_warnings, caught_warnings, warning_source
from helpers import QUICK_DROP_SPEC

DROP = QUICK_DROP_SPEC
SCIPY_RTOL = "At least one element of `rtol` is too small."


def scipy_warns() -> None:
    """A real scipy warning: solve_ivp raising a tolerance it cannot honour."""
    solve_ivp(lambda t, y: -y, (0.0, 0.1), [1.0], rtol=1e-30)


@pytest.fixture
def warning_in_the_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    real = simulate_kind.simulate

    def simulate(*args, **kwargs):
        scipy_warns()
        return real(*args, **kwargs)

    monkeypatch.setattr(simulate_kind, "simulate", simulate)


def test_capture_records_the_warning_with_its_package_and_restores_printing() -> None:
    with capture_warnings() as log:
        scipy_warns()
        scipy_warns()  # the same warning again: one entry
        np.log(np.zeros(1))
        assert caught_warnings() == log.records()
    assert [(w.source, w.category) for w in log.warnings] == [("scipy", "UserWarning"), ("test_warnings_capture", "RuntimeWarning")]
    assert log.warnings[0].message.startswith(SCIPY_RTOL) and "\n" not in log.lines()[0]
    assert caught_warnings() == []
    with pytest.warns(UserWarning):  # outside a capture, warnings behave as before
        scipy_warns()


def test_captures_nest_and_keep_the_filters_in_force() -> None:
    with capture_warnings() as outer:
        with capture_warnings() as inner:
            scipy_warns()
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", category=RuntimeWarning)
                np.log(np.zeros(1))
        assert len(inner) == 1 and len(outer) == 1
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(UserWarning):
                scipy_warns()


def test_warning_source() -> None:
    assert warning_source("/x/lib/python3.11/site-packages/scipy/integrate/_ivp/ivp.py") == "scipy"
    assert warning_source("/x/lib/python3.11/site-packages/yaml.py") == "yaml"
    import twolink.sim.hybrid

    assert warning_source(twolink.sim.hybrid.__file__) == "twolink"  # a file of the installed package


def test_a_library_warning_during_a_run_is_one_line_and_recorded(tmp_path: Path, warning_in_the_simulation) -> None:
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(out)])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.stderr.splitlines() if "warning" in line.lower()]
    assert len(lines) == 1 and lines[0].startswith(f"drop: warning: scipy: UserWarning: {SCIPY_RTOL}")
    assert "ivp.py" not in result.stderr and "solver = method" not in result.stderr
    recorded = json.loads((out / "summary.json").read_text())["warnings"]
    assert [(w["source"], w["category"]) for w in recorded] == [("scipy", "UserWarning")]
    assert recorded[0]["message"].startswith(SCIPY_RTOL)

    quiet = CliRunner().invoke(main, ["-q", "run", str(spec), "--out", str(out)])
    assert quiet.exit_code == 0 and quiet.stderr == ""
    assert json.loads((out / "summary.json").read_text())["warnings"] == recorded


def test_a_run_without_warnings_records_none(tmp_path: Path) -> None:
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP)
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0 and "warning" not in result.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["warnings"] == []


def test_sweep_points_record_their_own_warnings_and_the_sweep_all(tmp_path: Path, monkeypatch) -> None:
    real = simulate_kind.simulate
    calls = {"n": 0}

    def simulate(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:  # only the second point warns
            scipy_warns()
        return real(*args, **kwargs)

    monkeypatch.setattr(simulate_kind, "simulate", simulate)
    spec = tmp_path / "sweep.yaml"
    spec.write_text(DROP.replace("name: drop", "name: masses") + "kind: sweep\nsweep: {parameter: robot.m1, values: [2.0, 4.0]}\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["run", str(spec), "--out", str(out)])
    assert result.exit_code == 0, result.output
    points = sorted((out / "points").iterdir())
    per_point = [json.loads((p / "summary.json").read_text())["warnings"] for p in points]
    assert per_point[0] == [] and [w["source"] for w in per_point[1]] == ["scipy"]
    assert json.loads((out / "summary.json").read_text())["warnings"] == per_point[1]


def test_a_file_outside_the_package_is_not_twolink_even_under_a_directory_named_twolink() -> None:
    # CI clones the project into .../twolink/, so its tests live under a directory of that name.
    import twolink.experiment.warnings_capture as wc

    assert warning_source("/tmp/x/twolink/tests/test_warnings_capture.py") == "test_warnings_capture"
    assert warning_source(wc.__file__) == "twolink"
    assert warning_source("/v/lib/python3.11/site-packages/scipy/integrate/_ivp/common.py") == "scipy"
