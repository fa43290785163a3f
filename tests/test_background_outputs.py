"""Figures and the recording written in forked processes beside the other outputs (issue 9):
same files, same errors, same warnings, and nothing left behind on an error or a signal.

`ForkedCall` is tested directly; the end-to-end tests run ``twolink run`` in a fresh
interpreter, where forking is allowed (the pytest process has threads of its own), once with
the fork and once with ``TWOLINK_FORK=0``, and compare.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import uuid
import warnings
from pathlib import Path

import pytest

from helpers import DROP_SPEC, SWEEP_SPEC
from twolink.experiment.warnings_capture import capture_warnings
from twolink.outputs.background import ForkedCall, ForkedCallError

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the fork path is Linux only")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _child_pid() -> int:
    return os.getpid()


def _fail() -> None:
    raise ValueError("the figure cannot be drawn")


def _warn() -> int:
    warnings.warn("a child's warning", RuntimeWarning, stacklevel=1)
    return 7


def _sleep() -> None:
    time.sleep(60)


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def test_forked_call_returns_the_childs_value_and_reaps_it() -> None:
    call = ForkedCall(_child_pid)
    child = call.result()
    assert child != os.getpid() and _gone(child)
    with pytest.raises(ForkedCallError):
        call.result()  # taken once


def test_forked_call_reraises_the_childs_exception() -> None:
    with pytest.raises(ValueError, match="^the figure cannot be drawn$"):
        ForkedCall(_fail).result()


def test_forked_call_reissues_the_childs_warnings_in_the_parent() -> None:
    with capture_warnings() as log:
        assert ForkedCall(_warn).result() == 7
    assert log.records() == [{"source": "test_background_outputs", "category": "RuntimeWarning",
                              "message": "a child's warning"}]  # issued from this file, as in process


def test_cancel_kills_and_reaps_the_child() -> None:
    call = ForkedCall(_sleep)
    pid = call._pid
    call.cancel()
    assert _gone(pid)
    call.cancel()  # twice is fine


def test_a_child_killed_by_a_signal_is_an_error() -> None:
    with pytest.raises(ForkedCallError, match="signal 9"):
        ForkedCall(_die).result()


PROBE = """\
import os, sys
import twolink.outputs.background as bg
import twolink.outputs.figures as figures
made = []
init = bg.ForkedCall.__init__
def counted(self, *args, **kwargs):
    init(self, *args, **kwargs)
    made.append(self._pid)
    print("CHILD", self._pid, flush=True)
bg.ForkedCall.__init__ = counted
if sys.argv[3] == "fail":
    def broken(*args, **kwargs):
        raise ValueError("the frames cannot be drawn")
    figures.frames_figure = broken
elif sys.argv[3] == "slow":
    import time
    def slow(*args, **kwargs):
        time.sleep(60)
    figures.frames_figure = slow
import twolink.experiment.kinds.simulate as simulate_kind
parent = os.getpid()
drawn_here, recorded_here = [], []
write_recording = simulate_kind._write_recording  # (importing rerun here would start threads: no fork)
def counted_recording(*args, **kwargs):
    if os.getpid() == parent:
        recorded_here.append(1)
    if sys.argv[3] == "recfail":
        import twolink.outputs.recording as recording
        def broken(*args, **kwargs):
            raise ValueError("the recording cannot be written")
        recording.log_run = broken
    elif sys.argv[3] == "recslow":
        import time
        time.sleep(60)
    return write_recording(*args, **kwargs)
simulate_kind._write_recording = counted_recording
draw = simulate_kind.simulate_figures
def counted_figures(*args, **kwargs):
    if os.getpid() == parent:
        drawn_here.append(1)
    return draw(*args, **kwargs)
simulate_kind.simulate_figures = counted_figures
from twolink.cli import main
try:
    main(["run", sys.argv[1], "--out", sys.argv[2]])
except SystemExit as stop:
    code = stop.code
print("DRAWN_IN_PARENT", len(drawn_here), flush=True)
print("RECORDED_IN_PARENT", len(recorded_here), flush=True)
print("FORKED", len(made), "EXIT", code, flush=True)
"""


#: The drop with its recording (DROP_SPEC writes none).
RECORDED_DROP_SPEC = DROP_SPEC.replace("outputs: {recording: false}", "outputs: {recording: true}")
assert RECORDED_DROP_SPEC != DROP_SPEC


def _probe(tmp_path: Path, out: Path, how: str = "", fork: bool = True, text: str = DROP_SPEC
           ) -> subprocess.CompletedProcess:
    spec = tmp_path / "drop.yaml"
    spec.write_text(text)
    env = {**os.environ, "TWOLINK_FORK": "1" if fork else "0"}
    return subprocess.run([sys.executable, "-c", PROBE, str(spec), str(out), how], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def test_figures_drawn_in_the_fork_equal_those_drawn_in_process(tmp_path: Path) -> None:
    forked = _probe(tmp_path, tmp_path / "forked")
    serial = _probe(tmp_path, tmp_path / "serial", fork=False)
    assert forked.stdout.split()[-4:] == ["FORKED", "1", "EXIT", "0"], forked.stderr
    assert serial.stdout.split()[-4:] == ["FORKED", "0", "EXIT", "0"], serial.stderr
    assert "DRAWN_IN_PARENT 0" in forked.stdout  # the child's figures were used, not drawn again
    assert "DRAWN_IN_PARENT 1" in serial.stdout
    pngs = sorted(p.name for p in (tmp_path / "serial").glob("*.png"))
    assert pngs == ["configuration.png", "forces_time.png", "frames.png"]
    for name in pngs:
        assert (tmp_path / "forked" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name
    figures_part = [(tmp_path / d / "report.md").read_text().split("## ")[1:] for d in ("forked", "serial")]
    assert [s for s in figures_part[0] if "![" in s] == [s for s in figures_part[1] if "![" in s]


def test_an_error_in_the_forked_figures_is_reported_as_in_process(tmp_path: Path) -> None:
    forked = _probe(tmp_path, tmp_path / "forked", "fail")
    serial = _probe(tmp_path, tmp_path / "serial", "fail", fork=False)
    assert "FORKED 1 EXIT 1" in forked.stdout and "FORKED 0 EXIT 1" in serial.stdout
    assert "ValueError: the frames cannot be drawn" in forked.stderr
    assert forked.stderr == serial.stderr and "Traceback" not in forked.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml"]  # no run, no staging directory left


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_the_fork_draws_stops_both_and_leaves_nothing(tmp_path: Path, sig: int) -> None:
    spec = tmp_path / "drop.yaml"
    spec.write_text(DROP_SPEC)
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", PROBE, str(spec), str(out), "slow"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    line = proc.stdout.readline()
    assert line.startswith("CHILD"), proc.stderr.read()
    child = int(line.split()[1])
    time.sleep(0.5)
    os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)  # Ctrl-C hits the group
    stdout, stderr = proc.communicate(timeout=60)
    assert f"EXIT {128 + sig}" in stdout, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    deadline = time.monotonic() + 10
    while not _gone(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone(child)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml"]


def _prepare_fails() -> None:
    raise ImportError("no matplotlib here")


def test_a_waiting_child_runs_its_work_once_submitted() -> None:
    call = ForkedCall.waiting(lambda: None)
    with pytest.raises(ForkedCallError, match="no work yet"):
        call.result()
    big = list(range(200_000))  # a pickle larger than a pipe's buffer: submit must not block
    call.submit(sum, big)
    assert call.result() == sum(big)


def test_a_waiting_child_reports_its_preparations_error_and_leaves_if_never_given_work() -> None:
    call = ForkedCall.waiting(_prepare_fails)
    call.submit(_child_pid)
    with pytest.raises(ImportError, match="no matplotlib here"):
        call.result()
    idle = ForkedCall.waiting()
    pid = idle._pid
    idle.cancel()
    assert _gone(pid)


_IDS = re.compile(r"(container|view)/[0-9a-f-]{36}")


def _nan_free(value: object) -> object:
    """``value`` with each NaN (a gap in a reference series) as the string "NaN": NaN != NaN."""
    if isinstance(value, list):
        return [_nan_free(v) for v in value]
    return "NaN" if isinstance(value, float) and value != value else value


def _recording_content(path: Path) -> dict:
    """Everything a ``.rrd`` holds but its ids and timestamps: the recording's chunks by entity
    and static/temporal in the order written, and the blueprint as the tree of its viewport
    (its containers and views are named by random UUIDs, replaced here by what they hold)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    content: dict = {}
    for chunk in reader.store().stream():
        batch = chunk.to_record_batch()
        columns = {name: _nan_free(batch.column(name).to_pylist()) for name in batch.schema.names
                   if name not in ("rerun.controls.RowId", "RecordingInfo:start_time")}
        content.setdefault((chunk.entity_path, chunk.is_static), []).append(columns)
    (entry,) = reader.blueprints()
    rows: dict[str, dict] = {}
    for chunk in reader.store(store=entry).stream():
        batch = chunk.to_record_batch()
        rows.setdefault(chunk.entity_path, {}).update(
            {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n})

    def resolve(value: object) -> object:
        if isinstance(value, str) and _IDS.fullmatch(value):
            return tree("/" + value)
        if isinstance(value, list):
            return [resolve(v) for v in value]
        return value

    def tree(entity: str) -> dict:
        node = {name: resolve(v) for name, v in rows.get(entity, {}).items()}
        if "ViewportBlueprint:root_container" in node:
            root = uuid.UUID(bytes=bytes(node.pop("ViewportBlueprint:root_container")[0]))
            node["root"] = tree(f"/container/{root}")
        for sub in rows:
            if sub.startswith(entity + "/") and "/" not in sub[len(entity) + 1:]:
                node[sub[len(entity) + 1:]] = tree(sub)
        return node

    assert all(_IDS.search(e) is None or e.startswith(("/container/", "/view/")) for e in rows)
    blueprint = {e: tree(e) for e in rows if not e.startswith(("/container/", "/view/"))}
    return {"recording": content, "blueprint": blueprint}


def test_the_recording_written_in_the_fork_equals_the_one_written_in_process(tmp_path: Path) -> None:
    forked = _probe(tmp_path, tmp_path / "forked", text=RECORDED_DROP_SPEC)
    serial = _probe(tmp_path, tmp_path / "serial", fork=False, text=RECORDED_DROP_SPEC)
    assert forked.stdout.split()[-4:] == ["FORKED", "2", "EXIT", "0"], forked.stderr  # figures, recording
    assert serial.stdout.split()[-4:] == ["FORKED", "0", "EXIT", "0"], serial.stderr
    assert "RECORDED_IN_PARENT 0" in forked.stdout and "RECORDED_IN_PARENT 1" in serial.stdout
    content = _recording_content(tmp_path / "forked" / "recording.rrd")
    assert content == _recording_content(tmp_path / "serial" / "recording.rrd")
    assert ("/angles/theta1", False) in content["recording"]
    views = re.findall(r"ViewBlueprint:display_name': \['([^']*)'", str(content["blueprint"]["/viewport"]))
    assert len(set(views)) == 9 and "Phase" in views  # the whole layout
    n = len((tmp_path / "serial" / "events.json").read_text())  # the same run otherwise
    assert n and (tmp_path / "forked" / "events.json").read_text() == (tmp_path / "serial" / "events.json").read_text()


def test_an_error_in_the_forked_recording_is_reported_as_in_process(tmp_path: Path) -> None:
    forked = _probe(tmp_path, tmp_path / "forked", "recfail", text=RECORDED_DROP_SPEC)
    serial = _probe(tmp_path, tmp_path / "serial", "recfail", fork=False, text=RECORDED_DROP_SPEC)
    assert "FORKED 2 EXIT 1" in forked.stdout and "FORKED 0 EXIT 1" in serial.stdout
    assert "ValueError: the recording cannot be written" in forked.stderr
    assert forked.stderr == serial.stderr and "Traceback" not in forked.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml"]  # no run, no staging directory left


def test_a_sigterm_while_the_fork_records_stops_all_and_leaves_nothing(tmp_path: Path) -> None:
    spec = tmp_path / "drop.yaml"
    spec.write_text(RECORDED_DROP_SPEC)
    proc = subprocess.Popen([sys.executable, "-c", PROBE, str(spec), str(tmp_path / "run"), "recslow"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines = [proc.stdout.readline(), proc.stdout.readline()]
    assert all(line.startswith("CHILD") for line in lines), proc.stderr.read()
    children = [int(line.split()[1]) for line in lines]
    time.sleep(1.0)  # the figures drawn, the recording asleep
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert f"EXIT {128 + signal.SIGTERM}" in stdout, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    deadline = time.monotonic() + 10
    while not all(_gone(child) for child in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert all(_gone(child) for child in children)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml"]


def test_a_waiting_child_leaves_when_its_pipe_closes_even_with_a_sibling_forked_after_it() -> None:
    first = ForkedCall.waiting()
    second = ForkedCall.waiting()  # holds no copy of the first one's pipe
    try:
        os.close(first._go)  # what the parent's exit does to it
        first._go = None
        deadline, pid, status = time.monotonic() + 10, 0, 0
        while pid == 0 and time.monotonic() < deadline:
            pid, status = os.waitpid(first._pid, os.WNOHANG)
            time.sleep(0.02)
        assert pid == first._pid and os.waitstatus_to_exitcode(status) == 0
        first._pid = None
        child = second._pid
        second.submit(_child_pid)  # and the sibling still works
        assert second.result() == child
    finally:
        first.cancel()
        second.cancel()


def test_only_a_processs_first_run_writes_in_children(tmp_path: Path) -> None:
    """The points of a sweep with all their outputs: the first point's figures and recording are
    written in children, the others' in process (importing matplotlib and rerun once, not in a
    new child for each point)."""
    full = SWEEP_SPEC.replace("outputs: {recording: false}", "outputs: {recording: true, points: full}")
    assert full != SWEEP_SPEC
    run = _probe(tmp_path, tmp_path / "sweep", text=full)
    assert run.stdout.split()[-4:] == ["FORKED", "2", "EXIT", "0"], run.stderr
    assert "DRAWN_IN_PARENT 1" in run.stdout and "RECORDED_IN_PARENT 1" in run.stdout
    for point in ("0-2", "1-4"):
        files = {p.name for p in (tmp_path / "sweep" / "points" / point).iterdir()}
        assert {"recording.rrd", "configuration.png", "frames.png", "report.md"} <= files, point


def test_a_run_without_report_forks_no_figure_process(tmp_path: Path) -> None:
    """``execute(..., report=False)`` (a point of a run made of many) draws nothing, so it starts
    no figure child (one used to be forked, killed unused, and the process's one fork spent)."""
    code = (
        "import sys\nfrom pathlib import Path\n"
        "from twolink.experiment.loader import load_spec\nfrom twolink.experiment.runner import execute\n"
        "from twolink.experiment.kinds import simulate\n"
        f"dest = Path({str(tmp_path / 'run')!r}); dest.mkdir()\n"
        "execute(load_spec('experiments/hop.yaml', ['outputs.recording=false']), dest, report=False)\n"
        "print('PREPARED', sorted(simulate._PREPARED_IN_A_CHILD), sorted(p.name for p in dest.iterdir()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "PREPARED [] ['events.json', 'spec.yaml', 'summary.json', 'trajectory.parquet']"


def test_the_recording_child_yields_the_cores_to_the_simulation_and_the_figures(tmp_path: Path) -> None:
    """The recording's child runs RECORDING_NICENESS steps nicer than the run (the figure child
    and the run itself keep theirs), so on a busy machine it does not slow what the run waits for."""
    code = (
        "import os\nfrom pathlib import Path\n"
        "from twolink.experiment.loader import load_spec\nfrom twolink.experiment.kinds import simulate\n"
        "spec = load_spec('experiments/hop.yaml')\n"
        f"dest = Path({str(tmp_path)!r})\n"
        "recorder, figures = simulate._recording_worker(dest, spec), simulate._figure_worker(dest, spec)\n"
        "recorder.submit(os.nice, 0)\nfigures.submit(os.nice, 0)\n"
        "print('NICE', os.nice(0), recorder.result(), figures.result(), simulate.RECORDING_NICENESS)\n"
    )
    env = {**os.environ, "TWOLINK_FORK": "1"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    word, run, recorder, figures, step = out.stdout.split()[-5:]
    assert word == "NICE" and int(step) > 0
    assert int(recorder) == min(int(run) + int(step), 19)
    assert int(figures) == int(run)
