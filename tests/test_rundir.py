"""The run-directory module: what it replaces, what it refuses and what a killed run leaves."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from twolink.experiment.rundir import OutputDirError, RunDirError, leftovers, read_run_file, staging


def test_staging_replaces_a_previous_run_and_leaves_nothing_beside_it(tmp_path: Path) -> None:
    out = tmp_path / "run"
    for text in ("first", "second"):
        with staging(out) as tmp:
            assert tmp.parent == tmp_path and tmp.name.startswith("run.tmp-")
            (tmp / "summary.json").write_text(text)
    assert (out / "summary.json").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"] and leftovers(out) == []


def test_staging_refuses_a_directory_that_is_not_a_run(tmp_path: Path) -> None:
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "thesis.tex").write_text("keep me")
    with pytest.raises(OutputDirError, match="not a twolink run directory"):
        with staging(tmp_path / "notes"):
            raise AssertionError("must not start")
    assert (tmp_path / "notes" / "thesis.tex").read_text() == "keep me" and leftovers(tmp_path / "notes") == []


def test_leftovers_are_the_staging_and_replaced_siblings_of_a_killed_run(tmp_path: Path) -> None:
    for name in ("run", "run.tmp-abc123", "run.old-0123abcd", "run2.tmp-x", "running", "other.tmp-y"):
        (tmp_path / name).mkdir()
    assert [p.name for p in leftovers(tmp_path / "run")] == ["run.old-0123abcd", "run.tmp-abc123"]


def test_read_run_file_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(RunDirError, match=r"summary\.json: missing \(not a run\)"):
        read_run_file(tmp_path, "summary.json", Path.read_text, "not a run")
    (tmp_path / "summary.json").write_text("{")
    with pytest.raises(RunDirError, match=r"summary\.json: cannot be read: ValueError: bad"):
        read_run_file(tmp_path, "summary.json", lambda p: (_ for _ in ()).throw(ValueError("bad")))


def test_provenance_dirty_flag_ignores_the_output_directories(tmp_path: Path, monkeypatch) -> None:
    """Regenerating reports/ (or writing runs/) must not make later runs look made from a dirty checkout."""
    import shutil
    import subprocess

    from twolink.experiment import rundir

    if shutil.which("git") is None:
        pytest.skip("git not installed")

    def git(*args: str) -> None:
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True,
                       capture_output=True)

    for name in ("pkg/code.py", "reports/hop/summary.json", "runs/hop/summary.json"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("1\n")
    git("init", "-q")
    git("add", "-A")
    git("commit", "-qm", "init")
    monkeypatch.setattr(rundir, "__file__", str(tmp_path / "pkg" / "code.py"))
    assert rundir.provenance()["git_dirty"] is False
    (tmp_path / "reports" / "hop" / "summary.json").write_text("2\n")
    (tmp_path / "runs" / "hop" / "summary.json").write_text("2\n")
    assert rundir.provenance()["git_dirty"] is False
    (tmp_path / "pkg" / "code.py").write_text("2\n")
    assert rundir.provenance()["git_dirty"] is True


@pytest.mark.skipif(os.name != "posix", reason="signals")
def test_an_interrupt_inside_a_c_callback_prints_no_traceback_and_is_raised_at_the_checkpoint(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """numba's compiler calls back into Python through ctypes; a SIGTERM there must not print
    "Exception ignored ... Traceback" (seen in CI on a first compile), and still interrupts."""
    import ctypes
    import signal

    from twolink.experiment.rundir import raise_if_interrupted, signals_as_interrupt

    printed: list = []  # what the interpreter's hook would print as "Exception ignored ... Traceback"
    monkeypatch.setattr(sys, "unraisablehook", printed.append)

    @ctypes.CFUNCTYPE(None)
    def callback() -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # the handler runs between these bytecodes and raises here
            pass

    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        with signals_as_interrupt():
            callback()  # the KeyboardInterrupt dies in the callback (unraisable)
            raise_if_interrupted()
    assert printed == []
    assert sys.unraisablehook == printed.append  # restored


def _race_before_rename(monkeypatch, out: Path, act) -> None:
    """Simulate another process acting on ``out`` just before `staging` renames it away."""
    from twolink.experiment import rundir

    real = os.rename
    done = []

    def rename(src, dst, *args, **kwargs):
        if Path(src) == out and not done:
            done.append(True)
            act()
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(rundir.os, "rename", rename)


def test_a_file_put_into_the_old_run_just_before_the_swap_is_kept(tmp_path: Path, monkeypatch) -> None:
    """The last refusal check runs on the directory once it is renamed away, not before."""
    out = tmp_path / "run"
    with staging(out) as tmp:
        (tmp / "summary.json").write_text('{"old": 1}')
    _race_before_rename(monkeypatch, out, lambda: (out / "user-notes.txt").write_text("mine"))
    with pytest.raises(OutputDirError, match="user-notes.txt"):
        with staging(out) as tmp:
            (tmp / "summary.json").write_text('{"new": 1}')
    monkeypatch.undo()
    assert (out / "user-notes.txt").read_text() == "mine" and (out / "summary.json").read_text() == '{"old": 1}'
    assert sorted(p.name for p in out.iterdir()) == [".twolink-run.json", "summary.json", "user-notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_the_owner_record_is_never_written_through_a_link(tmp_path: Path, monkeypatch) -> None:
    from twolink.experiment import rundir

    out = tmp_path / "run"
    with staging(out) as tmp:
        (tmp / "summary.json").write_text("{}")
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    real = rundir.replace_refusal

    def racing(path):  # a link put there after the check before the run
        why = real(path)
        if Path(path) == out and not os.path.lexists(out / rundir.OWNER_FILE):
            os.symlink(victim, out / rundir.OWNER_FILE)
        return why

    monkeypatch.setattr(rundir, "replace_refusal", racing)
    with pytest.raises(OutputDirError, match="cannot be replaced"):
        with staging(out) as tmp:
            (tmp / "summary.json").write_text("{}")
    assert victim.read_text() == "precious" and os.path.islink(out / rundir.OWNER_FILE)


def test_an_interrupt_is_forgotten_when_the_outermost_block_ends() -> None:
    """A later in-memory run in the same process (a notebook) must not stop at its first checkpoint."""
    import signal

    from twolink.experiment.rundir import raise_if_interrupted, signals_as_interrupt

    with pytest.raises(KeyboardInterrupt, match="SIGINT"):
        with signals_as_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10**6):  # the handler raises between these bytecodes
                pass
    raise_if_interrupted()  # no stale interrupt
    with signals_as_interrupt(deferred=True) as interrupted:
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10**6):
            pass
    assert interrupted() == "SIGTERM"  # what the block saw stays readable after it (the worker pools)
    raise_if_interrupted()


def test_in_a_thread_the_block_installs_nothing_and_keeps_the_main_threads_record() -> None:
    import signal
    import threading

    from twolink.experiment.rundir import signals_as_interrupt

    seen: list = []

    def in_thread() -> None:
        with signals_as_interrupt() as interrupted:
            seen.append((sys.unraisablehook, interrupted()))

    with signals_as_interrupt(deferred=True) as interrupted:
        hook = sys.unraisablehook
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10**6):
            pass
        thread = threading.Thread(target=in_thread)
        thread.start()
        thread.join(60)
        assert seen == [(hook, "SIGTERM")]
        assert interrupted() == "SIGTERM"


def test_a_signal_after_the_new_run_is_in_place_does_not_interrupt_it(tmp_path: Path, monkeypatch) -> None:
    """SIGTERM while the replaced run is being deleted: the new result is in place, the run is done."""
    import signal

    from twolink.experiment import rundir

    out = tmp_path / "run"
    with staging(out) as tmp:
        (tmp / "summary.json").write_text('{"old": 1}')
    real = rundir.shutil.rmtree

    def rmtree(path, *args, **kwargs):
        if ".old-" in Path(path).name:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10**6):  # a handler that raises does so between these bytecodes
                pass
        return real(path, *args, **kwargs)

    monkeypatch.setattr(rundir.shutil, "rmtree", rmtree)
    with staging(out) as tmp:
        (tmp / "summary.json").write_text('{"new": 1}')
    monkeypatch.undo()
    assert (out / "summary.json").read_text() == '{"new": 1}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    rundir.raise_if_interrupted()


def test_a_signal_before_the_new_run_is_in_place_interrupts_it_and_keeps_the_old_one(
        tmp_path: Path, monkeypatch) -> None:
    import signal

    from twolink.experiment import rundir

    out = tmp_path / "run"
    with staging(out) as tmp:
        (tmp / "summary.json").write_text('{"old": 1}')

    def signal_now() -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10**6):
            pass

    _race_before_rename(monkeypatch, out, signal_now)
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        with staging(out) as tmp:
            (tmp / "summary.json").write_text('{"new": 1}')
    monkeypatch.undo()
    assert (out / "summary.json").read_text() == '{"old": 1}'
    assert sorted(p.name for p in out.iterdir()) == [rundir.RUN_RECORD, "summary.json"]  # no owner record left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_refused_run_that_cannot_be_put_back_is_kept_unowned(tmp_path: Path, monkeypatch) -> None:
    """Refused once renamed away, and something took its name: it stays, and no later run removes it."""
    from twolink.experiment import rundir

    out = tmp_path / "run"
    with staging(out) as tmp:
        (tmp / "summary.json").write_text("{}")
    real = rundir.replace_refusal

    def racing(path):
        path = Path(path)
        if ".old-" in path.name:
            (path / "notes.txt").write_text("mine")  # written (through an open directory) during the run
            out.mkdir()
            (out / "other.txt").write_text("someone else's")
        return real(path)

    monkeypatch.setattr(rundir, "replace_refusal", racing)
    with pytest.raises(OutputDirError, match="cannot be put back"):
        with staging(out) as tmp:
            (tmp / "summary.json").write_text("{}")
    monkeypatch.undo()
    [old] = [p for p in leftovers(out) if ".old-" in p.name]
    assert (old / "notes.txt").read_text() == "mine" and not (old / rundir.OWNER_FILE).exists()
    assert len(rundir.clean_stale(out)) == 1 and (old / "notes.txt").is_file()
