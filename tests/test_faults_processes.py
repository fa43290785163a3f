"""Worker processes under signals and faults (issue 19, items 6 and 7).

* The pool itself: a task that kills its worker fails alone, workers that keep dying fail
  the tasks left at once.
* SIGTERM of ``twolink run MAP --jobs 2``, 20 times at random moments: exit 143 within 5 s,
  no staging directory and no worker process left.
* SIGKILL of the parent of a map's pool and of a batch's: no worker alive 5 s later (and the
  batch workers' staging directories removed).

These start real ``twolink`` processes and their spawned workers many times: the SIGTERM
loop takes about a minute on an idle 2-core machine (a try is a fresh interpreter and two
fresh workers, about 3 s), longer under load, hence its own time limit. The Dask faults of
item 8 are in test_faults_dask.py.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from twolink.experiment.rundir import leftovers

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals, /proc and prctl")

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}

#: Sliding-regulator points (about 10-20 ms each): a map that runs for several seconds on two workers.
SLIDE_MAP = {
    "name": "slidemap",
    "kind": "map",
    "initial": {"on_orbit": True},
    "controller": {"type": "regulator", "phi": "pi - 0.5", "orbit": {"amplitude": 0.15, "phase": 0.0},
                   "poles": [-5, -5, -5, -5]},
    "simulation": {"t_final": 4.0, "max_step": 0.01},
    "outputs": {"recording": False},
    "grid": {"controller.orbit.amplitude": {"start": 0.10, "stop": 0.20, "num": 24},
             "controller.orbit.phase": {"start": 0.0, "stop": 1.0, "num": 24}},
}

#: A sweep slow enough to be killed mid-run (the scipy reference integrator), as in test_batch_interrupt.
SLOW_SWEEP = """\
name: {name}
kind: sweep
initial: {{equilibrium: true}}
controller: {{type: regulator, orbit: {{amplitude: 0.15}}}}
simulation: {{t_final: 3.0, method: RK45}}
sweep: {{parameter: robot.m1, values: [1.5, 2.0, 2.5, 3.0, 3.5, 4.0]}}
outputs: {{recording: false}}
"""


def _write_map(tmp_path: Path, data: dict = SLIDE_MAP) -> Path:
    path = tmp_path / "map.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _twolink(*args: object, new_session: bool = False) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "twolink.cli", *map(str, args)], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=new_session)


def _wait_for(condition: Callable[[], bool], proc: subprocess.Popen, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (rc {proc.returncode}) before {what}: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} after {timeout} s")
        time.sleep(0.02)


def _stat(pid: int) -> tuple[int, int, str] | None:
    """(parent pid, start time in ticks, state) of process ``pid`` from /proc, None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return int(fields[1]), int(fields[19]), fields[0]


def _descendants(pid: int) -> dict[int, int]:
    """Every process below ``pid`` (its workers, their children, the resource tracker): pid -> start time."""
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (st := _stat(int(entry))) is not None:
            table[int(entry)] = st
    found: dict[int, int] = {}
    frontier = [pid]
    while frontier:
        parent = frontier.pop()
        for child, (ppid, start, _) in table.items():
            if ppid == parent and child not in found:
                found[child] = start
                frontier.append(child)
    return found


def _alive(processes: dict[int, int]) -> list[int]:
    """Those of ``processes`` still running (not gone, not a zombie, not a new process with a reused pid)."""
    alive = []
    for pid, start in processes.items():
        st = _stat(pid)
        if st is not None and st[1] == start and st[2] not in "ZX":
            alive.append(pid)
    return alive


def _kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL whatever is left of the test's own session ``proc`` leads (nothing, when all went well)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _gone_within(processes: dict[int, int], seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while _alive(processes) and time.monotonic() < deadline:
        time.sleep(0.05)
    return _alive(processes)


def _staging(out: Path) -> list[Path]:
    return [p for p in out.parent.iterdir() if p.name.startswith(out.name + ".tmp-")] if out.parent.exists() else []


# --------------------------------------------------------------------------- the worker pool


def _task(what: str) -> str:
    """A worker's task (module level: the spawned workers import it from here)."""
    if what == "raise":
        raise ValueError("no such point")
    if what == "die":
        os.kill(os.getpid(), signal.SIGKILL)
    return what.upper()


def _run_tasks(whats: list[str], workers: int = 2) -> dict[int, object]:
    from twolink.experiment.workers import run_in_workers

    done: dict[int, object] = {}
    run_in_workers(_task, [(i, (w,)) for i, w in enumerate(whats)], workers,
                   lambda key, result, error: done.setdefault(key, error if error is not None else result))
    return done


def test_a_task_that_kills_its_worker_fails_alone() -> None:
    from twolink.experiment.workers import WorkerDied

    done = _run_tasks(["a", "raise", "die", "b", "c"])
    assert [done[i] for i in (0, 3, 4)] == ["A", "B", "C"]
    assert isinstance(done[1], ValueError) and "in worker process" in "".join(done[1].__notes__)
    assert isinstance(done[2], WorkerDied)
    assert str(done[2]).endswith("ended by signal SIGKILL while running this task (tried 2 times)")


def test_workers_that_keep_dying_fail_the_tasks_left_at_once() -> None:
    from twolink.experiment.workers import WorkerDied

    start = time.monotonic()
    done = _run_tasks(["die"] * 12, workers=1)
    assert sorted(done) == list(range(12)) and all(isinstance(e, WorkerDied) for e in done.values())
    assert "tried 2 times" in str(done[0])
    assert all(str(done[i]).startswith("not run: 3 worker processes died in a row, the last: worker process ")
               for i in range(1, 12))
    assert time.monotonic() - start < 60  # a handful of workers started, not one per task


# --------------------------------------------------------------------------- SIGTERM (item 6)


@pytest.mark.timeout(900)  # 20 fresh interpreters with two fresh workers each: ~1 min idle, more under load
def test_sigterm_stops_a_map_pool_every_time(tmp_path: Path) -> None:
    """Before: 5 of 12 SIGTERMs hung (ProcessPoolExecutor's shutdown waiting on a lock the
    interrupt left held, or on every queued point). Odd tries are signalled while the
    workers compute, even ones at a random moment of the start; every fourth try signals
    the whole process group, as a terminal does."""
    spec = _write_map(tmp_path)
    rng = random.Random(19)
    for i in range(20):
        out, cache = tmp_path / f"out{i}" / "map", tmp_path / f"cache{i}"
        group = i % 4 == 3
        proc = _twolink("run", spec, "--jobs", 2, "--cache-dir", cache, "--out", out, new_session=True)
        try:
            _wait_for(lambda: bool(_staging(out)), proc, "staging directory")
            if i % 2:
                _wait_for(lambda: next(cache.rglob("*.json"), None) is not None, proc, "computed point")
            time.sleep(rng.uniform(0.0, 1.0 if i % 2 else 1.5))
            processes = _descendants(proc.pid)
            os.killpg(proc.pid, signal.SIGTERM) if group else proc.send_signal(signal.SIGTERM)
            sent = time.monotonic()
            _, err = proc.communicate(timeout=60)
            took = time.monotonic() - sent
        finally:
            _kill_session(proc)
        what = f"try {i} ({'group' if group else 'pid'}, {len(processes)} children): rc {proc.returncode}, {took:.1f} s"
        assert proc.returncode == 128 + signal.SIGTERM, f"{what}\n{err}"
        assert took < 5.0, what
        assert "Traceback" not in err and err.strip().endswith("was left as it was"), f"{what}\n{err}"
        assert not out.exists() and leftovers(out) == [], what
        assert _gone_within(processes, 2.0) == [], what  # the workers reaped; the resource tracker ends on EOF


# --------------------------------------------------------------------------- SIGKILL of the parent (item 7)


@pytest.mark.timeout(300)
def test_sigkill_of_a_map_leaves_no_worker(tmp_path: Path) -> None:
    """Before: the workers stayed, blocked on the pool's shared queue, ~290 MB each."""
    out, cache = tmp_path / "map", tmp_path / "cache"
    proc = _twolink("run", _write_map(tmp_path), "--jobs", 2, "--cache-dir", cache, "--out", out, new_session=True)
    try:
        _wait_for(lambda: next(cache.rglob("*.json"), None) is not None, proc, "computed point")
        processes = _descendants(proc.pid)
        assert len(processes) >= 2
        proc.kill()
        proc.wait()
        assert _gone_within(processes, 5.0) == []
    finally:
        _kill_session(proc)


@pytest.mark.timeout(300)
def test_sigkill_of_a_batch_leaves_no_worker_and_no_staging(tmp_path: Path) -> None:
    """The workers get SIGTERM when their parent dies, so each removes its run's staging directory."""
    specs = tmp_path / "specs"
    specs.mkdir()
    for name in ("a", "b"):
        (specs / f"{name}.yaml").write_text(SLOW_SWEEP.format(name=name))
    out = tmp_path / "out"
    proc = _twolink("batch", specs, "--jobs", 2, "--out-root", out, new_session=True)
    try:
        _wait_for(lambda: out.is_dir() and len([p for p in out.iterdir() if ".tmp-" in p.name]) == 2, proc,
                  "two runs under way")
        processes = _descendants(proc.pid)
        proc.kill()
        proc.wait()
        assert _gone_within(processes, 5.0) == []
        assert sorted(p.name for p in out.iterdir()) == []
    finally:
        _kill_session(proc)


# --------------------------------------------------------------------------- a map point that kills its worker


def _point_that_kills_its_worker(spec: dict) -> dict:
    """`evaluate_point`, except that a point of robot.m1 = 2 (every point when m3 = 9) kills its worker."""
    from twolink.experiment.points import evaluate_point

    if spec["robot"]["m1"] == 2.0 or spec["robot"]["m3"] == 9.0:
        os.kill(os.getpid(), signal.SIGKILL)
    return evaluate_point(spec)


def _dying_map(tmp_path: Path, m3: float) -> Path:
    return _write_map(tmp_path, {
        "name": "dyingmap", "kind": "map", "initial": {"y": 0.1, "theta1": 0.81, "theta2": 1.02},
        "controller": {"type": "zero"}, "simulation": {"t_final": 0.15}, "outputs": {"recording": False},
        "grid": {"robot.m1": [1.0, 2.0, 3.0], "robot.m3": [m3]}})


@pytest.mark.timeout(300)
def test_a_map_point_whose_worker_dies_fails_alone(tmp_path: Path, monkeypatch) -> None:
    """Before: the WorkerDied ended the whole map, an internal error (exit 1)."""
    from click.testing import CliRunner

    from twolink.cli import main
    from twolink.experiment import map_run
    from twolink.outputs.dataset import read_json

    monkeypatch.setattr(map_run, "evaluate_point", _point_that_kills_its_worker)
    cache, out = tmp_path / "cache", tmp_path / "o"
    result = CliRunner().invoke(main, ["run", str(_dying_map(tmp_path, 5.0)), "--jobs", "2", "--cache-dir",
                                       str(cache), "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows, _ = __import__("twolink.outputs.map_table", fromlist=["read_map_rows"]).read_map_rows(out / "map.parquet")
    died = [r for r in rows if r["robot.m1"] == 2.0]
    assert [(r["outcome"], r["reason"]) for r in died] == [("integration_failed", "worker_process_died")]
    assert "ended by signal SIGKILL while running this task (tried 2 times)" in died[0]["message"]
    assert all(r["reason"] != "worker_process_died" for r in rows if r["robot.m1"] != 2.0)
    summary = read_json(out / "summary.json")
    assert summary["category_counts"]["integration_failed: worker_process_died"] == 1
    assert len(list(cache.rglob("*.json"))) == 2  # the dead worker's point is not cached


@pytest.mark.timeout(300)
def test_a_map_whose_workers_keep_dying_is_one_line(tmp_path: Path, monkeypatch) -> None:
    from click.testing import CliRunner

    from twolink.cli import main
    from twolink.experiment import map_run

    monkeypatch.setattr(map_run, "evaluate_point", _point_that_kills_its_worker)
    out = tmp_path / "o"
    result = CliRunner().invoke(main, ["run", str(_dying_map(tmp_path, 9.0)), "--jobs", "2", "--cache-dir",
                                       str(tmp_path / "cache"), "--out", str(out)])
    assert result.exit_code == 2, result.output
    last = result.output.splitlines()[-1]
    assert last.startswith("twolink run: the map's worker processes keep dying (not run: ") and \
        last.endswith("; the points computed so far are in the point cache"), result.output
    assert not out.exists() and leftovers(out) == []


def _task_or_hang(what: str) -> str:
    if what == "hang":
        while True:
            time.sleep(60)
    return what.upper()


def test_a_task_that_never_returns_is_killed_after_the_task_timeout() -> None:
    """Before: run_in_workers had no bound on a task (a hang in native code waited for ever)."""
    from twolink.experiment.workers import WorkerDied, run_in_workers

    done: dict[int, object] = {}
    start = time.monotonic()
    run_in_workers(_task_or_hang, [(i, (w,)) for i, w in enumerate(["a", "hang", "b", "c"])], 2,
                   lambda key, result, error: done.setdefault(key, error if error is not None else result),
                   task_timeout=3.0)
    assert time.monotonic() - start < 3.0 + 30.0
    assert [done[i] for i in (0, 2, 3)] == ["A", "B", "C"]
    assert isinstance(done[1], WorkerDied) and str(done[1]).endswith("killed: this task ran longer than 3 s")


def test_a_maps_point_wall_limit_follows_max_wall_time() -> None:
    from twolink.experiment.map_run import POINT_WALL_SLACK, point_wall_limit

    assert point_wall_limit([(0, {"simulation": {"max_wall_time": 5.0}}),
                             (1, {"simulation": {"max_wall_time": 2.0}})]) == 10.0 + POINT_WALL_SLACK
    assert point_wall_limit([(0, {"simulation": {"max_wall_time": 5.0}}), (1, {"simulation": {}})]) is None


def _run_one_or_die(spec_path: str, *args: object) -> object:
    from twolink.experiment.batch import _run_one

    if Path(spec_path).stem == "die":
        os.kill(os.getpid(), signal.SIGKILL)
    return _run_one(spec_path, *args)


@pytest.mark.timeout(300)
def test_a_batch_spec_whose_worker_dies_is_an_error_row(tmp_path: Path, monkeypatch) -> None:
    """The batch's side of the map's dead-worker point: the spec's row, not a crash (it was so already)."""
    from twolink.experiment import batch

    monkeypatch.setattr(batch, "_run_one", _run_one_or_die)
    specs = tmp_path / "specs"
    specs.mkdir()
    for name in ("die", "fine"):
        (specs / f"{name}.yaml").write_text(yaml.safe_dump({
            "name": name, "kind": "simulate", "initial": {"y": 0.1, "theta1": 0.81, "theta2": 1.02},
            "controller": {"type": "zero"}, "simulation": {"t_final": 0.15}, "outputs": {"recording": False}}))
    rows = {Path(r.spec).stem: r for r in batch.run_batch([specs], tmp_path / "out", jobs=2)}
    assert rows["fine"].status != batch.ERROR, rows["fine"]
    assert rows["die"].status == batch.ERROR
    assert rows["die"].errors[0].startswith("WorkerDied: worker process ") and \
        rows["die"].errors[0].endswith("ended by signal SIGKILL while running this task (tried 2 times)")
    assert batch.exit_code(rows.values()) == 1
