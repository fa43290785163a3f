"""``twolink report RUN_DIR`` re-validates what it reads (issue 8, item 7): an invalid saved
spec.yaml, or a summary.json that disagrees with it, is refused with exit 2 and one message."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from helpers import DROP_SPEC_EXPECTING
from twolink.cli import main

DROP = DROP_SPEC_EXPECTING


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("report")
    (root / "drop.yaml").write_text(DROP)
    result = CliRunner().invoke(main, ["run", str(root / "drop.yaml"), "--out", str(root / "run")])
    assert result.exit_code == 0, result.output
    return root / "run"


@pytest.fixture
def run_dir(saved_run: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(saved_run, tmp_path / "run"))


def _report(run_dir: Path):
    result = CliRunner().invoke(main, ["report", str(run_dir)])
    assert "Traceback" not in result.output
    return result


def _edit_summary(run_dir: Path, edit) -> None:
    path = run_dir / "summary.json"
    summary = json.loads(path.read_text())
    edit(summary)
    path.write_text(json.dumps(summary))


def test_an_untouched_run_re_renders(run_dir: Path) -> None:
    before = (run_dir / "report.md").read_text()
    assert _report(run_dir).exit_code == 0
    assert (run_dir / "report.md").read_text() == before


def test_an_invalid_saved_spec_is_refused(run_dir: Path) -> None:
    """The issue's case: appending ``robot: {m1: -1}`` to spec.yaml gave exit 0."""
    with open(run_dir / "spec.yaml", "a") as f:
        f.write("robot: {m1: -1}\n")
    result = _report(run_dir)
    assert result.exit_code == 2 and "spec.yaml" in result.output


def test_a_valid_but_edited_spec_is_refused(run_dir: Path) -> None:
    path = run_dir / "spec.yaml"
    path.write_text(path.read_text().replace("m1: 2.0", "m1: 3.0"))
    result = _report(run_dir)
    assert result.exit_code == 2
    assert "robot.m1 is 2 but spec.yaml gives 3" in result.output and "disagree" in result.output


@pytest.mark.parametrize("edit, words", [
    (lambda s: s["robot"].update(m1=5.0), "robot.m1 is 5 but spec.yaml gives 2"),
    (lambda s: s.update(spec_hash="0" * 64), "spec_hash is 000"),
    (lambda s: s.update(name="other"), "name is other but spec.yaml gives drop"),
    (lambda s: s.update(outcome="measured"), "outcome 'measured' is not an outcome of a simulate run"),
    (lambda s: s["metrics"].update(t_end=0.1), "expectations do not follow"),
])
def test_a_summary_that_disagrees_with_the_spec_is_refused(run_dir: Path, edit, words: str) -> None:
    _edit_summary(run_dir, edit)
    result = _report(run_dir)
    assert result.exit_code == 2 and words in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1
