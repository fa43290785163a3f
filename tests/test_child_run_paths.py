"""A saved run's files name its child runs' directories (a sweep's ``sweep.json`` rows and its
summary's ``points``); ``twolink report`` and `twolink.open_run` take only a plain relative path
inside the run (issue 19, item 3). Before, ``run_dir / row["dir"]`` was joined unchecked: an
absolute or ``../`` entry re-rendered another run's report, and ``"."`` recursed until
RecursionError (exit 1 with a traceback line)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

import twolink
from helpers import SWEEP_SPEC
from twolink.cli import main
from twolink.experiment.rundir import RunDirError, child_run_dir

SENTINEL = "not re-rendered\n"


@pytest.fixture(scope="module")
def saved_sweep(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sweep")
    spec = SWEEP_SPEC.replace("outputs: {recording: false}", "outputs: {recording: false, points: full}")
    assert "points: full" in spec  # each point with its own report
    (root / "sweep.yaml").write_text(spec)
    result = CliRunner().invoke(main, ["run", str(root / "sweep.yaml"), "--out", str(root / "run")])
    assert result.exit_code == 0, result.output
    return root / "run"


@pytest.fixture
def layout(saved_sweep: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the sweep, and beside it another run (a copy of one point) whose report is a sentinel."""
    run = Path(shutil.copytree(saved_sweep, tmp_path / "run"))
    rows = json.loads((run / "sweep.json").read_text())["rows"]
    other = Path(shutil.copytree(run / rows[0]["dir"], tmp_path / "other"))
    (other / "report.md").write_text(SENTINEL)
    return run, other


def _set_dir(run: Path, entry: str, file: str = "sweep.json") -> None:
    path = run / file
    data = json.loads(path.read_text())
    (data["rows"] if file == "sweep.json" else data["metrics"]["points"])[0]["dir"] = entry
    path.write_text(json.dumps(data))


def _refused(run: Path, file: str, entry: str) -> None:
    result = CliRunner().invoke(main, ["report", str(run)])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    assert lines[0].startswith(f"{run / file}: child run directory {entry!r}"), lines[0]
    with pytest.raises(RunDirError, match="child run directory"):
        twolink.open_run(run)


def test_an_untouched_sweep_re_renders_its_points(layout) -> None:
    run, _ = layout
    rows = json.loads((run / "sweep.json").read_text())["rows"]
    point = run / rows[0]["dir"] / "report.md"
    before = point.read_text()
    point.write_text(SENTINEL)
    assert CliRunner().invoke(main, ["report", str(run)]).exit_code == 0
    assert point.read_text() == before  # a child inside the run is re-rendered as before


@pytest.mark.parametrize("how", ["absolute", "parent"])
def test_a_child_outside_the_run_is_refused_and_nothing_outside_is_rendered(layout, how: str) -> None:
    run, other = layout
    entry = str(other) if how == "absolute" else "../other"
    _set_dir(run, entry)
    _refused(run, "sweep.json", entry)
    assert (other / "report.md").read_text() == SENTINEL


def test_the_run_itself_as_its_child_is_refused_not_recursed(layout) -> None:
    run, _ = layout
    _set_dir(run, ".")
    _refused(run, "sweep.json", ".")


def test_a_summary_point_linking_outside_is_refused(layout) -> None:
    run, _ = layout
    _set_dir(run, "../other", "summary.json")
    _refused(run, "summary.json", "../other")


def test_a_child_through_a_symbolic_link_is_refused(layout) -> None:
    run, other = layout
    rows = json.loads((run / "sweep.json").read_text())["rows"]
    shutil.rmtree(run / rows[0]["dir"])
    os.symlink(other, run / rows[0]["dir"])
    _refused(run, "sweep.json", rows[0]["dir"])
    assert (other / "report.md").read_text() == SENTINEL


@pytest.mark.parametrize("entry", ["", "/etc", "a/../b", "./a", "a//b", "a\\b", "a\nb", 3, None])
def test_child_run_dir_refuses_what_is_not_a_plain_path(tmp_path: Path, entry) -> None:
    with pytest.raises(RunDirError, match=r"sweep\.json: child run directory"):
        child_run_dir(tmp_path, entry, "sweep.json")


def test_child_run_dir_joins_a_plain_path(tmp_path: Path) -> None:
    assert child_run_dir(tmp_path, "points/0-1.5", "sweep.json") == tmp_path / "points" / "0-1.5"
