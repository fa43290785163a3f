"""Write an output in a forked child process while the parent goes on with the others.

A run's figures, recording and dataset are independent once the trajectory exists, and on
a machine with two cores drawing the figures (matplotlib import included) and writing the
recording (rerun import included) in children beside the parent's dataset and simulation
shortens a run by the time those imports take. `ForkedCall` runs one function in a
child made with ``os.fork`` (the child has the parent's data without pickling it) and hands
back its return value, its exception or its warnings to the parent:

* `ForkedCall.result` waits for the child and returns the value, re-raises the child's
  exception in the parent (so the caller's error message is the same as for a call in
  process) and re-issues its warnings there (so they are captured as they would be);
* `ForkedCall.cancel` kills and reaps the child (on any error or interrupt of the parent,
  before its staging directory is removed); the child also dies with the parent;
* the child leaves with ``os._exit``: no atexit handler or buffered output of the parent's
  runs twice;
* a child closes its copies of the pipes of the calls made before it, so each waiting child
  still sees its own pipe close when the parent closes it.

`can_fork` says whether forking is safe here: on Linux, in a process whose only Python thread
is the main one and whose native threads are unnamed (they carry the process's own name, as
the worker pools of OpenBLAS and Arrow do; those prepare for a fork with ``pthread_atfork`` and
the child does not need them) or jemalloc's background thread. A second Python thread (a
notebook kernel, a Dask worker) or a named native thread (a Rerun stream's) rules it out. An
unnamed thread of some other library is taken for such a pool: that is the check's assumption,
not something it can verify. ``TWOLINK_FORK=0`` turns forking off.

`ForkedCall.result` waits as long as the child works (drawing a long run's figures may take
a while), with no timeout: a child stopped on a lock that a foreign thread held at the fork
would make the run wait for ever (interrupt it; nothing half-written is left).
"""

from __future__ import annotations

import gc
import os
import pickle
import signal
import sys
import threading
import warnings
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["ForkedCall", "can_fork", "die_with_parent", "ForkedCallError"]

_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)


class ForkedCallError(RuntimeError):
    """The child died without reporting (killed by a signal, or its result could not be pickled)."""


#: Names of native threads a fork may leave behind (besides those named like the process:
#: unnamed pools such as OpenBLAS's and Arrow's).
FORK_SAFE_THREADS = frozenset({"jemalloc_bg_thd"})


def _thread_names() -> list[str] | None:
    """The kernel's name of each thread of this process (None if unknown)."""
    try:
        return [Path(f"/proc/self/task/{tid}/comm").read_text().strip() for tid in os.listdir("/proc/self/task")]
    except OSError:
        return None


def can_fork() -> bool:
    """True when a `ForkedCall` may be made here (see the module docstring)."""
    if os.environ.get("TWOLINK_FORK", "1").strip() == "0":
        return False
    if (not sys.platform.startswith("linux") or not hasattr(os, "fork") or not hasattr(os, "memfd_create")
            or threading.active_count() != 1):
        return False
    names = _thread_names()
    try:
        me = Path("/proc/self/comm").read_text().strip()
    except OSError:
        return False
    return names is not None and all(name == me or name in FORK_SAFE_THREADS for name in names)


def die_with_parent(parent: int, signum: int = signal.SIGKILL) -> None:
    """In a child process: have ``signum`` sent to it when its parent (pid ``parent``) dies.

    Linux: prctl ``PR_SET_PDEATHSIG``; elsewhere nothing (a child then notices when its pipe
    to the parent closes). The kernel sends the signal when the *thread* that started the
    child ends, and not at all if the parent died before this call, hence the check of the
    parent's pid after it: a child already orphaned gets ``signum`` at once.
    """
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signum)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:
        os.kill(os.getpid(), signum)


class ForkedCall:
    """``fn(*args, **kwargs)`` running in a forked child process.

    Parameters
    ----------
    fn : callable
        Runs in the child; its return value and any exception must be picklable (an
        exception that is not comes back as `ForkedCallError` with its text).

    See `waiting` for a child started before its work is known.
    """

    #: The calls of this process whose child is running (a later child closes their pipes).
    _live: weakref.WeakSet[ForkedCall] = weakref.WeakSet()

    def __init__(self, fn: Callable[..., Any] | None, *args: Any, _prepare: Callable[[], Any] | None = None,
                 **kwargs: Any) -> None:
        read, write = os.pipe()
        self._go: int | None = None
        self._job: int | None = None
        if fn is None:  # the job comes later (`submit`): its pickle in a memory file, its length through a pipe
            self._job = os.memfd_create("twolink-job", os.MFD_CLOEXEC)
            go_read, self._go = os.pipe()
        freeze = gc.get_freeze_count() == 0  # (a program that froze objects itself keeps them frozen)
        if freeze:
            gc.freeze()  # the child's collector then leaves the parent's objects (and their pages) alone
        try:
            with warnings.catch_warnings():  # Python >= 3.12 warns of any thread; can_fork vetted them
                warnings.filterwarnings("ignore", message=r".*use of fork\(\) may lead to deadlocks",
                                        category=DeprecationWarning)
                parent = os.getpid()
                pid = os.fork()
        except BaseException:  # e.g. no memory or process left for a child
            if freeze:
                gc.unfreeze()
            for fd in (read, write, self._go, self._job, go_read if fn is None else None):
                if fd is not None:
                    os.close(fd)
            self._go = self._job = None
            raise
        if pid == 0:  # the child: never returns
            os.close(read)
            self._close_siblings()
            if fn is None:
                os.close(self._go)
                self._child(write, parent, _prepare, lambda: self._receive(go_read, self._job))
            self._child(write, parent, None, lambda: (fn, args, kwargs))
        if freeze:
            gc.unfreeze()
        os.close(write)
        if fn is None:
            os.close(go_read)
        self._pid: int | None = pid
        self._read: int | None = read
        ForkedCall._live.add(self)

    @staticmethod
    def _close_siblings() -> None:
        """In a new child: close its copies of the pipes of the children forked before it, so
        that each of those sees its parent's end close only when the parent closes it."""
        for other in list(ForkedCall._live):
            for name in ("_read", "_go", "_job"):
                fd = getattr(other, name, None)
                if fd is not None:
                    setattr(other, name, None)
                    os.close(fd)
            other._pid = None  # not this child's to kill or reap

    @classmethod
    def waiting(cls, prepare: Callable[[], Any] | None = None) -> ForkedCall:
        """A child that runs ``prepare()`` now (e.g. imports) and then waits for `submit`.

        Its work can start while the parent computes what it needs; a child never given
        work leaves quietly when `cancel` (or the parent's exit) closes its pipe.
        """
        return cls(None, _prepare=prepare)

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        """Give a `waiting` child its work: ``fn(*args, **kwargs)`` (pickled: a module-level
        function and picklable arguments). Does not wait for the child."""
        if self._go is None or self._job is None:
            raise ForkedCallError("this call already has its work")
        payload = memoryview(pickle.dumps((fn, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL))
        done = 0
        while done < len(payload):
            done += os.pwrite(self._job, payload[done:], done)
        try:
            os.write(self._go, len(payload).to_bytes(8, "little"))
        except BrokenPipeError:
            pass  # the child is gone: `result` says so
        go, job, self._go, self._job = self._go, self._job, None, None  # cleared first: a signal in
        os.close(go)  # between must not leave a number that `cancel` would close a second time
        os.close(job)

    @staticmethod
    def _receive(go: int, job: int) -> tuple:
        """(fn, args, kwargs) once the parent has sent them; leave quietly if it never will."""
        head = b""
        while len(head) < 8:
            chunk = os.read(go, 8 - len(head))
            if not chunk:
                os._exit(0)  # no work: the parent cancelled, or is gone
            head += chunk
        size, parts, done = int.from_bytes(head, "little"), [], 0
        while done < size:
            parts.append(os.pread(job, size - done, done))
            done += len(parts[-1])
        return pickle.loads(b"".join(parts))

    @staticmethod
    def _child(write: int, parent: int, prepare: Callable[[], Any] | None, job: Callable[[], tuple]) -> None:
        code = 1
        try:
            for sig in _SIGNALS:  # die at once on an interrupt; the parent reports it and cleans up
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    signal.signal(sig, signal.SIG_DFL)
            die_with_parent(parent)
            with warnings.catch_warnings(record=True) as caught:  # the filters in force are kept
                try:
                    failed = None
                    try:
                        if prepare is not None:
                            prepare()
                    except BaseException as err:  # noqa: BLE001 - reported as the work's error
                        failed = err
                    fn, args, kwargs = job()
                    if failed is not None:
                        raise failed
                    outcome: tuple = ("value", fn(*args, **kwargs))
                except BaseException as err:  # noqa: BLE001 - handed to the parent, re-raised there
                    outcome = ("error", err)
            shown = [(str(w.message), w.category, w.filename, w.lineno) for w in caught]
            try:
                payload = pickle.dumps((outcome, shown))
            except Exception as err:  # noqa: BLE001 - e.g. an exception with unpicklable arguments
                what = outcome[1] if outcome[0] == "error" else err
                payload = pickle.dumps((("error", ForkedCallError(f"{type(what).__name__}: {what}")), shown))
            view = memoryview(payload)
            while view:
                view = view[os.write(write, view):]
            code = 0
        finally:
            os._exit(code)

    def result(self) -> Any:
        """Wait for the child; return its value or raise its exception (its warnings re-issued here)."""
        if self._pid is None:
            raise ForkedCallError("the call was cancelled or its result already taken")
        if self._go is not None:
            raise ForkedCallError("the call has no work yet (see submit)")
        try:
            chunks = []
            while chunk := os.read(self._read, 1 << 16):
                chunks.append(chunk)
            _, status = os.waitpid(self._pid, 0)
            self._pid = None
        finally:
            self.cancel()
        if not chunks:
            why = (f"killed by signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status)
                   else f"exit status {os.waitstatus_to_exitcode(status)}")
            raise ForkedCallError(f"the output writer process died without a result ({why})")
        (kind, value), shown = pickle.loads(b"".join(chunks))
        for message, category, filename, lineno in shown:
            warnings.warn_explicit(message, category, filename, lineno)
        if kind == "error":
            raise value
        return value

    def cancel(self) -> None:
        """Kill and reap the child if it is still there, close the pipe; safe to call twice."""
        pid, self._pid = self._pid, None
        if pid is not None:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            while True:
                try:
                    os.waitpid(pid, 0)
                    break
                except InterruptedError:
                    continue
                except ChildProcessError:
                    break
        for name in ("_read", "_go", "_job"):
            fd = getattr(self, name, None)
            if fd is not None:
                setattr(self, name, None)  # first: see `submit`
                os.close(fd)

    def __del__(self) -> None:
        if any(getattr(self, name, None) is not None for name in ("_pid", "_read", "_go", "_job")):
            self.cancel()
