"""What a run killed with SIGKILL leaves, and how a later run cleans it (issue 8, item 5)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from helpers import QUICK_DROP_SPEC
from twolink.cli import main
from twolink.experiment import rundir
from twolink.experiment.rundir import OWNER_FILE, clean_stale, leftovers, staging

ROOT = Path(__file__).resolve().parents[1]


def _dead_pid() -> int:
    """The pid of a process that has ended (not reused this soon on a machine with pid_max >> 1)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _owned(directory: Path, pid: int, **extra) -> Path:
    directory.mkdir()
    record = {"program": "twolink", "pid": pid, "start": None, "boot_id": None, "host": os.uname().nodename}
    record.update(extra)
    (directory / OWNER_FILE).write_text(json.dumps(record))
    return directory


def test_a_sigkilled_run_leaves_staging_that_the_next_run_removes(tmp_path: Path) -> None:
    """SIGKILL a real `twolink run` while it writes, then run again into the same directory."""
    spec = tmp_path / "drop.yaml"
    spec.write_text(QUICK_DROP_SPEC)
    out = tmp_path / "runs" / "hop"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "twolink.cli", "run", str(ROOT / "experiments" / "hop.yaml"),
                             "--out", str(out)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        # once the staging directory has its owner record (written just after the directory is
        # made: a kill in between leaves one the next run cannot identify, a window of microseconds
        # that a 5 ms poll on a loaded machine did hit)
        while (not any((d / OWNER_FILE).is_file() for d in leftovers(out)) and proc.poll() is None
               and time.monotonic() < deadline):
            time.sleep(0.005)
        assert leftovers(out), "the run never created its staging directory"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    [stale] = leftovers(out)
    assert (stale / OWNER_FILE).is_file()  # what proves it twolink's and its owner's pid

    result = CliRunner().invoke(main, ["-v", "run", str(spec), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert f"removed {stale}, left by a killed run (pid {proc.pid} is no longer running)" in result.output
    assert leftovers(out) == [] and sorted(p.name for p in out.parent.iterdir()) == ["hop"]
    assert not (out / OWNER_FILE).exists()


def test_clean_stale_keeps_live_and_unidentified_directories_and_says_why(tmp_path: Path) -> None:
    out = tmp_path / "run"
    dead = _owned(tmp_path / "run.tmp-dead", _dead_pid())
    alive = _owned(tmp_path / "run.tmp-alive", os.getpid())
    foreign = _owned(tmp_path / "run.tmp-foreign", _dead_pid(), host="another-host")
    rebooted = _owned(tmp_path / "run.tmp-boot", os.getpid(), boot_id="not-this-boot")
    (tmp_path / "run.tmp-mine").mkdir()  # no owner record: e.g. made by hand
    (tmp_path / "other.tmp-x").mkdir()  # another run's sibling: not looked at
    problems = clean_stale(out)
    assert not dead.exists() and not rebooted.exists()
    assert alive.exists() and foreign.exists() and (tmp_path / "run.tmp-mine").exists()
    assert len(problems) == 2
    assert any("run.tmp-foreign" in p and "host another-host" in p for p in problems)
    assert any("run.tmp-mine" in p and f"no {OWNER_FILE}" in p and "remove it by hand" in p for p in problems)
    assert (tmp_path / "other.tmp-x").exists()


def test_a_run_killed_while_replacing_its_result_gets_the_old_one_back(tmp_path: Path) -> None:
    """Killed between renaming <out> away and renaming the new run in: <out> is missing."""
    out = tmp_path / "run"
    old = _owned(tmp_path / "run.old-0123abcd", _dead_pid())
    (old / "summary.json").write_text("{}")
    half = _owned(tmp_path / "run.tmp-abc", _dead_pid())
    assert clean_stale(out) == []
    assert (out / "summary.json").read_text() == "{}" and not (out / OWNER_FILE).exists()
    assert not old.exists() and not half.exists()


def test_staging_removes_its_owner_record_from_the_result(tmp_path: Path) -> None:
    out = tmp_path / "run"
    for _ in range(2):
        with staging(out) as tmp:
            assert (tmp / OWNER_FILE).is_file()
            (tmp / "summary.json").write_text("{}")
    assert sorted(p.name for p in out.iterdir()) == [rundir.RUN_RECORD, "summary.json"]  # the run record stays
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root can remove a directory without write permission")
def test_an_unremovable_replaced_directory_is_reported(tmp_path: Path, caplog) -> None:
    out = tmp_path / "locked" / "run"
    out.parent.mkdir()
    stale = _owned(out.parent / "run.tmp-x", _dead_pid())
    (stale / "sub").mkdir()
    (stale / "sub" / "f").write_text("x")
    os.chmod(stale / "sub", 0o500)
    try:
        problems = clean_stale(out)
    finally:
        os.chmod(stale / "sub", 0o700)
    assert len(problems) == 1 and "cannot be removed; remove it by hand" in problems[0]
    assert any("cannot be removed" in r.getMessage() for r in caplog.records)


def test_a_replaced_directory_that_cannot_be_removed_is_reported(tmp_path: Path, monkeypatch, caplog) -> None:
    """<out>.old-* left behind when the previous run cannot be deleted: a warning, not silence."""
    from twolink.experiment import rundir

    out = tmp_path / "run"
    with staging(out) as tmp:
        (tmp / "summary.json").write_text("{}")
    monkeypatch.setattr(rundir.shutil, "rmtree", lambda path, ignore_errors=False: None)  # e.g. EACCES inside
    with staging(out) as tmp:
        (tmp / "summary.json").write_text("{}")
    [old] = [p for p in leftovers(out) if ".old-" in p.name]
    assert any(f"{old}: the replaced run directory cannot be removed; remove it by hand" in r.getMessage()
               for r in caplog.records if r.levelname == "WARNING")
    monkeypatch.undo()
    # Its owner record names this (living) process: a later run leaves it alone, silently.
    assert clean_stale(out) == [] and old.is_dir() and (old / rundir.OWNER_FILE).is_file()
