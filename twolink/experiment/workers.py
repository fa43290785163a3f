"""Worker processes for `twolink batch --jobs N` and a map's local pool: spawned, stopped within a bound, gone with their parent.

`run_in_workers(fn, tasks, workers, on_done)` runs ``fn(*args)`` for each task in ``workers``
spawned processes, one task at a time each, and calls ``on_done(key, result, error)`` in this
process as each ends. It is what `concurrent.futures.ProcessPoolExecutor` was used for before
(issue 19), without its failure modes here:

* **No threads, no locks in this process.** The executor's manager and queue-feeder threads
  and its futures' locks turned a SIGTERM into a deadlock: the KeyboardInterrupt raised at an
  arbitrary instruction of the main thread could leave a future's lock held (the manager
  thread then waited on it for ever), or land while the points were being queued, outside the
  clean-up, so that shutdown waited for every queued point. Here signals are deferred for the
  whole pool (`rundir.signals_as_interrupt(deferred=True)`), the loop looks at them every
  `POLL` seconds, and an interrupt (or any error) stops the workers: SIGTERM, and SIGKILL for
  one still running `STOP_GRACE` seconds later. The interrupt then goes on as a
  KeyboardInterrupt naming the signal (``twolink`` exits 128 + its number).
* **A worker ends with its parent.** Each worker has a pipe of its own whose other end only
  this process holds, so an idle worker reading it sees the parent go (the executor's workers
  shared one queue, each holding its write end, and waited on it for ever); on Linux the
  kernel also sends a busy worker SIGTERM when the parent dies (`die_with_parent`).
* **Signals in a worker.** SIGINT is ignored (Ctrl-C reaches the whole foreground process
  group; the parent decides and stops the workers); SIGTERM is the parent's request to stop,
  at its default action unless the task turns it into clean-up (a batch worker's run removes
  its staging directory, `rundir.staging`).
* **A worker that dies** (killed, out of memory) fails only its task, after one more try on a
  new worker (a SIGTERM sent to the whole process group kills the workers a moment before the
  parent sees its own). After more than two deaths per worker in a row (workers that cannot
  start, or tasks that all kill them) the tasks left fail at once instead.
* **A task that never returns** (a hang in native code) is bounded only when ``task_timeout``
  is given: its worker is killed (SIGKILL) that many seconds after the task started, and the
  task fails with `WorkerDied` without another try. None (the default): no limit.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
import traceback
from collections import deque
from collections.abc import Callable, Hashable, Iterable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from ..outputs.background import die_with_parent
from .rundir import raise_if_interrupted, signals_as_interrupt

__all__ = ["POLL", "STOP_GRACE", "WorkerDied", "WorkersKeepDying", "run_in_workers"]

#: Seconds between looks at the signals while waiting for the workers.
POLL = 0.25
#: Seconds a worker has to end after SIGTERM (a batch worker removes its staging) before SIGKILL.
STOP_GRACE = 2.0
#: Tries of a task whose worker process died.
_TRIES = 2


class WorkerDied(RuntimeError):
    """A worker process ended while it ran a task (killed, out of memory, a crash in native code)."""


class WorkersKeepDying(WorkerDied):
    """A task not run because the worker processes kept dying (more than two deaths per worker in a row)."""


def _serve(conn: Connection, parent: int) -> None:
    """A worker's life: tasks ``(fn, args)`` from ``conn`` until None or the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent, signal.SIGTERM)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if task is None:
            return
        fn, args = task
        try:
            reply: tuple[bool, Any] = (True, fn(*args))
        except Exception as err:  # noqa: BLE001 - handed to the parent
            err.add_note(f"in worker process {os.getpid()}:\n{traceback.format_exc().rstrip()}")
            reply = (False, err)
        try:
            conn.send(reply)
        except OSError:
            return
        except Exception as err:  # noqa: BLE001 - a result or an exception that cannot be pickled
            what = reply[1] if not reply[0] else err
            conn.send((False, RuntimeError(f"{type(what).__name__}: {what}")))


class _Worker:
    """One worker process, its end of the pipe and the task it runs (None: idle)."""

    def __init__(self, context: Any) -> None:
        self.conn, child = context.Pipe(duplex=True)
        self.process = context.Process(target=_serve, args=(child, os.getpid()), name="twolink-worker")
        try:
            self.process.start()
        finally:
            child.close()  # only the worker holds its end: it sees ours close when we are gone
        self.task: tuple[Hashable, tuple, int] | None = None
        self.started = 0.0  # time.monotonic() when it was given its task

    def give(self, fn: Callable[..., Any], task: tuple[Hashable, tuple, int]) -> None:
        self.task, self.started = task, time.monotonic()
        try:
            self.conn.send((fn, task[1]))
        except OSError:
            pass  # the worker is gone: its sentinel says so

    def bury(self) -> str:
        """Reap a worker that died; say how it ended."""
        self.process.join(1.0)
        self.conn.close()
        return f"worker process {self.process.pid} ended {_how(self.process.exitcode)}"

    def reply(self) -> tuple[bool, Any] | None:
        """The worker's reply if it sent one, None if it died instead."""
        try:
            if self.conn.poll():
                return self.conn.recv()
        except (EOFError, OSError):
            pass
        except Exception as err:  # noqa: BLE001 - e.g. an exception that cannot be rebuilt here
            return False, RuntimeError(f"the reply of worker process {self.process.pid} cannot be read: {err}")
        return None


def _how(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"by signal {-code}"
    return f"with exit code {code}"


def _stop(pool: Sequence[_Worker], orderly: bool) -> None:
    """End every worker: idle ones by closing their task stream when ``orderly``, others by
    SIGTERM, then SIGKILL for any still running after `STOP_GRACE`; each reaped within a bound."""
    for w in pool:
        if orderly and w.task is None:
            try:
                w.conn.send(None)
            except OSError:
                pass
        elif w.process.exitcode is None:
            w.process.terminate()
    deadline = time.monotonic() + STOP_GRACE
    for w in pool:
        w.process.join(max(0.0, deadline - time.monotonic()))
    for w in pool:
        if w.process.exitcode is None:
            w.process.kill()
            w.process.join(1.0)
        w.conn.close()


def _overdue(busy: Sequence[_Worker], task_timeout: float | None) -> list[_Worker]:
    """Those of ``busy`` whose task has run longer than ``task_timeout`` seconds, killed (SIGKILL) and reaped."""
    if task_timeout is None:
        return []
    now = time.monotonic()
    late = [w for w in busy if now - w.started > task_timeout]
    for w in late:
        w.process.kill()
        w.process.join(1.0)
    return late


def run_in_workers(fn: Callable[..., Any], tasks: Iterable[tuple[Hashable, tuple]], workers: int,
                   on_done: Callable[[Hashable, Any, BaseException | None], None], *,
                   task_timeout: float | None = None) -> None:
    """Run ``fn(*args)`` for each ``(key, args)`` of ``tasks`` in ``workers`` spawned processes.

    ``on_done(key, result, None)`` or ``on_done(key, None, error)`` is called here as each task
    ends (completion order); ``error`` is the exception ``fn`` raised (its traceback in the
    worker as a note) or `WorkerDied`. ``fn`` and the arguments must be picklable (``fn`` a
    module-level function). An exception from ``on_done``, or a signal (see the module
    docstring), stops the workers and propagates. ``task_timeout``: seconds a task may run
    before its worker is killed and it fails with `WorkerDied` (None: no limit).
    """
    queue = deque((key, args, 0) for key, args in tasks)
    context = multiprocessing.get_context("spawn")
    pool: list[_Worker] = []
    deaths = 0  # worker deaths since the last reply
    orderly = False
    with signals_as_interrupt(deferred=True) as interrupted:
        try:
            for _ in range(min(workers, len(queue))):
                pool.append(_Worker(context))
                pool[-1].give(fn, queue.popleft())
            while any(w.task is not None for w in pool):
                raise_if_interrupted()
                busy = [w for w in pool if w.task is not None]
                ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=POLL))
                for w in _overdue([w for w in busy if w.conn not in ready], task_timeout):
                    key = w.task[0]
                    w.task = None
                    pool.remove(w)
                    w.conn.close()
                    on_done(key, None, WorkerDied(f"worker process {w.process.pid} killed: this task ran longer "
                                                  f"than {task_timeout:g} s"))
                    if queue:
                        pool.append(w := _Worker(context))
                        w.give(fn, queue.popleft())
                for w in busy:
                    if w not in pool:
                        continue
                    if w.conn not in ready and w.process.sentinel not in ready:
                        continue
                    (key, args, tries), reply = w.task, w.reply()
                    w.task = None
                    if reply is not None:
                        deaths = 0
                        on_done(key, *((reply[1], None) if reply[0] else (None, reply[1])))
                    else:
                        raise_if_interrupted()  # e.g. killed by the signal that stops this process
                        deaths += 1
                        died = w.bury()
                        pool.remove(w)
                        if deaths > 2 * workers:  # they cannot start, or every task kills them
                            for k, _, _ in [(key, args, tries), *queue]:
                                on_done(k, None, WorkersKeepDying(f"not run: {deaths} worker processes died in a row, "
                                                            f"the last: {died}"))
                            queue.clear()
                            continue
                        pool.append(w := _Worker(context))
                        if tries + 1 < _TRIES:
                            w.give(fn, (key, args, tries + 1))
                            continue
                        on_done(key, None, WorkerDied(f"{died} while running this task (tried {_TRIES} times)"))
                    if queue:
                        w.give(fn, queue.popleft())
            orderly = True
        finally:
            _stop(pool, orderly)
    if interrupted():  # a signal after the last look (the handlers in force now raise at once)
        raise KeyboardInterrupt(interrupted())
