"""A run with overrides (issue 8, item 8): its own directory by default, and the spec's
expectations reported but not enforced (they are for the spec as written)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from click.testing import CliRunner

from helpers import DROP_SPEC_EXPECTING
from twolink.cli import main

DROP = DROP_SPEC_EXPECTING


def test_overrides_go_to_their_own_directory_and_do_not_fail_on_expectations(tmp_path: Path) -> None:
    (tmp_path / "drop.yaml").write_text(DROP)
    runner = CliRunner()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        plain = runner.invoke(main, ["run", "drop.yaml"])
        assert plain.exit_code == 0, plain.output
        assert f"output: {Path('runs') / 'drop'}" in plain.output
        changed = runner.invoke(main, ["run", "drop.yaml", "simulation.t_final=0.1"])
        again = runner.invoke(main, ["run", "drop.yaml", "simulation.t_final=0.1"])
    finally:
        os.chdir(cwd)
    assert changed.exit_code == 0, changed.output
    assert "expectations: 0/1 passed; not enforced, the run has overrides" in changed.output
    dirs = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert len(dirs) == 2 and dirs[0] == "drop" and dirs[1].startswith("drop+")
    assert again.exit_code == 0 and sorted(p.name for p in (tmp_path / "runs").iterdir()) == dirs
    summary = json.loads((tmp_path / "runs" / dirs[1] / "summary.json").read_text())
    assert summary["overrides"] == ["simulation.t_final=0.1"] and summary["expectations_enforced"] is False
    assert "not enforced: the run has overrides" in (tmp_path / "runs" / dirs[1] / "report.md").read_text()
    # The spec as written still fails on its expectations.
    assert json.loads((tmp_path / "runs" / "drop" / "summary.json").read_text())["expectations_enforced"] is True
