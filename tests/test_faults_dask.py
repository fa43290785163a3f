"""Dask faults (issue 19, item 8): each one line (exit 2, `MapError`) within a bound.

Malformed addresses and ``--scheduler ''``, a silent listener, HTTP servers, a worker's
address, a scheduler with no worker and one whose only worker is killed mid-map; against
servers on loopback made here and a real scheduler (a `distributed.LocalCluster` in this
process, TCP on 127.0.0.1; the killed worker is a ``dask worker`` process of its own).
"""

from __future__ import annotations

import contextlib
import http.server
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from test_faults_processes import ENV, ROOT, _kill_session, _twolink, _write_map
from twolink.cli import main
from twolink.experiment import map_run
from twolink.experiment.loader import validate_mapping
from twolink.experiment.rundir import leftovers

distributed = pytest.importorskip("distributed")


def _cli(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture
def drop_map(tmp_path: Path, monkeypatch) -> Path:
    monkeypatch.setenv("TWOLINK_CACHE_DIR", str(tmp_path / "cache"))
    data = {"name": "dropmap", "kind": "map", "initial": {"y": 0.1, "theta1": 0.81, "theta2": 1.02},
            "controller": {"type": "zero"}, "simulation": {"t_final": 0.15}, "outputs": {"recording": False},
            "grid": {"robot.m1": [1.0, 2.0], "robot.m3": [5.0]}}
    return _write_map(tmp_path, data)


@pytest.mark.parametrize("address, words", [
    ("", "empty"),
    ("127.0.0.1", "no port"),
    ("tcp://127.0.0.1", "no port"),
    ("[::1", "'[::1' is not host:port"),
    ("tcp://:8786", "no host"),
    ("tcp://127.0.0.1:70000", "port 70000 is not in 1-65535"),
    ("foo://127.0.0.1:8786", "unknown address scheme 'foo'"),
    ("tls://127.0.0.1:8786", "tls:// needs TLS certificates"),
])
def test_a_malformed_scheduler_address_is_one_line(drop_map: Path, tmp_path: Path, address: str, words: str) -> None:
    """Before: rc 1 with a raw ValueError or TypeError, and ``--scheduler ''`` ran the map locally."""
    result = _cli("run", drop_map, "--out", tmp_path / "o", "--scheduler", address)
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and result.output.startswith(f"twolink run: scheduler address {address!r}: ")
    assert words in result.output
    assert not (tmp_path / "o").exists() and not (tmp_path / "cache").exists()


def test_an_empty_scheduler_is_refused_by_the_api_too(tmp_path: Path) -> None:
    spec = validate_mapping(yaml.safe_load(_write_map(tmp_path).read_text()))
    with pytest.raises(map_run.MapError, match="empty"):
        map_run.run_map(spec, tmp_path / "o", quiet=True, use_cache=False, scheduler="")


class _Reply400(http.server.BaseHTTPRequestHandler):
    """An HTTP server that answers whatever it is sent at once (before any newline)."""

    def handle(self) -> None:
        self.request.recv(65536)
        self.request.sendall(b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
        time.sleep(0.5)


@contextmanager
def _server(kind: str) -> Iterator[str]:
    """A TCP server on loopback that is not a Dask scheduler; yields its address."""
    if kind == "silent":  # listens (the kernel completes the TCP handshake) and never answers
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        sock.listen(8)
        try:
            yield f"tcp://127.0.0.1:{sock.getsockname()[1]}"
        finally:
            sock.close()
        return
    handler = _Reply400 if kind == "http-400" else http.server.SimpleHTTPRequestHandler
    handler.log_message = lambda *args: None  # type: ignore[method-assign]
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.parametrize("kind", ["silent", "http.server", "http-400"])
def test_a_server_that_is_not_a_scheduler_is_one_line_within_the_timeout(drop_map: Path, tmp_path: Path,
                                                                         monkeypatch, kind: str) -> None:
    """Before: a silent listener hung for ever (distributed bounds only the TCP connect), and
    an HTTP reply was read as a frame of 3.07 EiB (rc 1, MemoryError)."""
    monkeypatch.setattr(map_run, "DASK_CONNECT_TIMEOUT", "0.5s")
    with _server(kind) as address:
        start = time.monotonic()
        result = _cli("run", drop_map, "--out", tmp_path / "o", "--scheduler", address)
        took = time.monotonic() - start
    assert result.exit_code == 2, result.output
    lines = result.output.splitlines()
    assert len(lines) == 2 and lines[1].startswith(f"twolink run: cannot connect to the Dask scheduler at {address}: ")
    assert ("no Dask handshake" in lines[1]) or ("does not speak Dask's protocol" in lines[1]), lines[1]
    assert took < 0.5 + 2.0 + 10.0  # the bound, and slack for a loaded machine
    assert not (tmp_path / "o").exists()


@pytest.fixture
def scheduler() -> Iterator[object]:
    """A real scheduler on loopback TCP, in this process, with no worker."""
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        yield cluster


def test_a_workers_address_is_not_a_schedulers(drop_map: Path, tmp_path: Path, scheduler) -> None:
    scheduler.scale(1)
    with scheduler.get_client() as client:
        client.wait_for_workers(1, timeout=60)
        [worker] = client.scheduler_info()["workers"]
    result = _cli("run", drop_map, "--out", tmp_path / "o", "--scheduler", worker)
    assert result.exit_code == 2, result.output
    assert result.output.splitlines()[-1] == (f"twolink run: cannot connect to the Dask scheduler at {worker}: it is "
                                              "a Dask Worker, not a scheduler; give the address `dask scheduler` prints")


def test_a_scheduler_without_workers_is_given_up_on(drop_map: Path, tmp_path: Path, scheduler) -> None:
    start = time.monotonic()
    result = _cli("run", drop_map, "--out", tmp_path / "o", "--scheduler", scheduler.scheduler_address,
                  "--no-workers-timeout", 1)
    took = time.monotonic() - start
    assert result.exit_code == 2, result.output
    assert result.output.splitlines()[-1] == (f"twolink run: no Dask worker at {scheduler.scheduler_address} for 1 s; "
                                              "2 of 2 points not computed (the others are in the point cache)")
    assert took < 1.0 + 10.0
    assert not (tmp_path / "o").exists()


@pytest.mark.timeout(300)
def test_the_only_worker_killed_mid_map_stops_it(tmp_path: Path, monkeypatch, scheduler) -> None:
    """Before: the run waited for ever, printing nothing."""
    monkeypatch.setenv("TWOLINK_CACHE_DIR", str(tmp_path / "cache"))
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", scheduler.scheduler_address, "--no-nanny",
         "--nthreads", "1", "--no-dashboard"],
        cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    killed: list[float] = []

    def kill_after_a_few_points() -> None:
        deadline = time.monotonic() + 120
        while len(list((tmp_path / "cache").rglob("*.json"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        worker.kill()
        killed.append(time.monotonic())

    try:
        with scheduler.get_client() as client:
            client.wait_for_workers(1, timeout=120)
        spec = validate_mapping(yaml.safe_load(_write_map(tmp_path).read_text()))
        killer = threading.Thread(target=kill_after_a_few_points, daemon=True)
        killer.start()
        with pytest.raises(map_run.MapError, match=r"no Dask worker at .* for 2 s; \d+ of 576 points not computed"):
            map_run.run_map(spec, tmp_path / "o", quiet=True, scheduler=scheduler.scheduler_address,
                            no_workers_timeout=2.0)
        stopped = time.monotonic()
    finally:
        worker.kill()
        worker.wait()
    assert killed and stopped - killed[0] < 2.0 + 10.0
    assert len(list((tmp_path / "cache").rglob("*.json"))) >= 3  # what was computed is kept
    assert not (tmp_path / "o").exists() and leftovers(tmp_path / "o") == []


@contextmanager
def _scheduler_and_worker(tmp_path: Path) -> Iterator[tuple[subprocess.Popen, str]]:
    """A ``dask scheduler`` process on loopback and one ``dask worker`` of it; yields the
    scheduler process and its address. Both are continued (SIGCONT) and killed at the end."""
    file = tmp_path / "scheduler.json"
    sched = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
         "--no-dashboard", "--scheduler-file", file], cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.monotonic() + 120
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)  # written whole
        import json
        address = json.loads(file.read_text())["address"]
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--no-nanny", "--nthreads", "1",
             "--no-dashboard"], cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=120)
        yield sched, address
    finally:
        for proc in (sched, worker):
            if proc is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGCONT)
                proc.kill()
                proc.wait()


def _stop_after_a_few_points(cache: Path, sched: subprocess.Popen, stopped: list[float]) -> threading.Thread:
    def stop() -> None:
        deadline = time.monotonic() + 120
        while len(list(cache.rglob("*.json"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(sched.pid, signal.SIGSTOP)
        stopped.append(time.monotonic())

    thread = threading.Thread(target=stop, daemon=True)
    thread.start()
    return thread


@pytest.mark.timeout(300)
def test_a_scheduler_that_stops_answering_mid_map_stops_it(tmp_path: Path, monkeypatch) -> None:
    """Before: ``Client.scheduler_info`` (no bound) waited for ever on the stopped scheduler,
    the signals only recorded (unkillable but by SIGKILL)."""
    monkeypatch.setenv("TWOLINK_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(map_run, "DASK_CONNECT_TIMEOUT", "2s")
    stopped: list[float] = []
    with _scheduler_and_worker(tmp_path) as (sched, address):
        _stop_after_a_few_points(tmp_path / "cache", sched, stopped)
        result = _cli("run", _write_map(tmp_path), "--out", tmp_path / "o", "--scheduler", address)
        ended = time.monotonic()
    assert result.exit_code == 2, result.output
    assert result.output.splitlines()[-1] == (f"twolink run: the Dask scheduler at {address} did not answer within "
                                              "2 s (stopped, or the network is down); the points computed so far "
                                              "are in the point cache")
    assert stopped and ended - stopped[0] < 2.0 + 1.0 + 10.0
    assert not (tmp_path / "o").exists() and leftovers(tmp_path / "o") == []


@pytest.mark.timeout(300)
def test_sigterm_while_the_scheduler_does_not_answer_exits_143(tmp_path: Path) -> None:
    """The run waits on the stopped scheduler (``connect_timeout`` 10 s); a SIGTERM ends it at once."""
    cache, out = tmp_path / "cache", tmp_path / "o"
    stopped: list[float] = []
    with _scheduler_and_worker(tmp_path) as (sched, address):
        proc = _twolink("run", _write_map(tmp_path), "--out", out, "--scheduler", address, "--cache-dir", cache,
                        new_session=True)
        try:
            _stop_after_a_few_points(cache, sched, stopped).join(130)
            assert stopped, "the scheduler was not stopped"
            time.sleep(1.5)  # the run now waits for the scheduler's answer (a look each second)
            proc.send_signal(signal.SIGTERM)
            sent = time.monotonic()
            _, err = proc.communicate(timeout=60)
            took = time.monotonic() - sent
        finally:
            _kill_session(proc)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert took < 5.0, took
    assert "Traceback" not in err, err
    assert not out.exists() and leftovers(out) == []
