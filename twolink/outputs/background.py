"""Write an output in a forked child process while the parent goes on with the others.

A run's figures, recording and dataset are independent once the trajectory exists, and on
a machine with two cores drawing the figures (matplotlib import included) beside the
recording (rerun) halves the time the outputs take. `ForkedCall` runs one function in a
child made with ``os.fork`` (the child has the parent's data without pickling it) and hands
back its return value, its exception or its warnings to the parent:

* `ForkedCall.result` waits for the child and returns the value, re-raises the child's
  exception in the parent (so the caller's error message is the same as for a call in
  process) and re-issues its warnings there (so they are captured as they would be);
* `ForkedCall.cancel` kills and reaps the child (on any error or interrupt of the parent,
  before its staging directory is removed); the child also dies with the parent;
* the child leaves with ``os._exit``: no atexit handler or buffered output of the parent's
  runs twice.

`can_fork` says whether forking is safe here: on Linux, in a process whose only Python thread
is the main one and whose other threads are the worker pools of the numeric libraries, which
prepare for a fork (``pthread_atfork``) and which the child does not need: OpenBLAS (numpy,
scipy), Arrow's pools and jemalloc's background thread. A thread of anything else (a Rerun
stream, a notebook kernel, a Dask worker) rules it out. ``TWOLINK_FORK=0`` turns it off.
"""

from __future__ import annotations

import gc
import os
import pickle
import signal
import sys
import threading
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["ForkedCall", "can_fork", "ForkedCallError"]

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
    if not sys.platform.startswith("linux") or not hasattr(os, "fork") or threading.active_count() != 1:
        return False
    names = _thread_names()
    try:
        me = Path("/proc/self/comm").read_text().strip()
    except OSError:
        return False
    return names is not None and all(name == me or name in FORK_SAFE_THREADS for name in names)


def _die_with_parent() -> None:
    """Ask the kernel to kill this (child) process when its parent dies (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


class ForkedCall:
    """``fn(*args, **kwargs)`` running in a forked child process.

    Parameters
    ----------
    fn : callable
        Runs in the child; its return value and any exception must be picklable (an
        exception that is not comes back as `ForkedCallError` with its text).
    """

    def __init__(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        read, write = os.pipe()
        gc.freeze()  # the child's collector then leaves the parent's objects (and their pages) alone
        with warnings.catch_warnings():  # Python >= 3.12 warns of any thread; can_fork vetted them
            warnings.filterwarnings("ignore", message=r".*use of fork\(\) may lead to deadlocks",
                                    category=DeprecationWarning)
            pid = os.fork()
        if pid == 0:  # the child: never returns
            os.close(read)
            self._child(write, fn, args, kwargs)
        gc.unfreeze()
        os.close(write)
        self._pid: int | None = pid
        self._read = read

    @staticmethod
    def _child(write: int, fn: Callable[..., Any], args: tuple, kwargs: dict) -> None:
        code = 1
        try:
            for sig in _SIGNALS:  # die at once on an interrupt; the parent reports it and cleans up
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    signal.signal(sig, signal.SIG_DFL)
            _die_with_parent()
            with warnings.catch_warnings(record=True) as caught:  # the filters in force are kept
                try:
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
        if self._read is not None:
            os.close(self._read)
            self._read = None

    def __del__(self) -> None:
        if getattr(self, "_pid", None) is not None or getattr(self, "_read", None) is not None:
            self.cancel()
