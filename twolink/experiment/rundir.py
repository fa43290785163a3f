"""The run directory on disk: atomic staging and replacement, signals, leftovers, provenance.

Every run (and every point of a sweep) is written into a temporary sibling ``<out>.tmp-XXXX``
(`staging`). Only when everything has been written is ``<out>`` replaced: the old one is
renamed to ``<out>.old-XXXXXXXX``, the new one renamed in, the old one deleted. On any
error, KeyboardInterrupt or SIGINT/SIGTERM/SIGHUP (see `signals_as_interrupt`) the staging
directory is removed and a previous ``<out>`` is left as it was. An existing ``<out>`` is
replaced only when it is empty or a previous run (it holds ``summary.json`` or ``spec.yaml``).

A process killed with SIGKILL (or by the out-of-memory killer) cannot clean up, so each
staging directory, and each replaced directory while it is being deleted, holds an owner
record (``.twolink-owner.json``: pid, process start time, boot id, host). Before staging,
`clean_stale` removes the siblings of ``<out>`` whose owner is provably dead (same host, and
another boot, or no such process, or a process started at another time); one that replaced
``<out>`` and never finished is put back when ``<out>`` is missing. What it removes is
logged at INFO on the ``twolink`` logger (shown with ``-v``); what it cannot remove or
cannot identify, and a replaced directory that cannot be deleted, at WARNING.

`read_run_file` reads one file of a saved run and turns any damage into a `RunDirError`
naming the file; `provenance` is what ``summary.json`` records about the code that ran.
Nothing else in twolink decides where a run's directory goes or how it is swapped in.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import platform
import socket
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from .. import __version__

__all__ = [
    "RunDirError",
    "OutputDirError",
    "SPEC_FILE",
    "SUMMARY_FILE",
    "REPORT_FILE",
    "RUN_MARKERS",
    "PROVENANCE_PACKAGES",
    "DEFAULT_ROOT",
    "default_out_dir",
    "is_replaceable",
    "leftovers",
    "clean_stale",
    "OWNER_FILE",
    "signals_as_interrupt",
    "raise_if_interrupted",
    "staging",
    "read_run_file",
    "provenance",
]

#: Package versions recorded in the provenance (distribution names).
PROVENANCE_PACKAGES = ("numpy", "scipy", "pydantic", "rerun-sdk", "matplotlib", "pyarrow")
#: The files every run directory has (the report only with ``outputs.report``); a kind adds its own.
SPEC_FILE, SUMMARY_FILE, REPORT_FILE = "spec.yaml", "summary.json", "report.md"
#: Files that mark a directory as a previous run (only such directories, or empty ones, are replaced).
RUN_MARKERS = (SUMMARY_FILE, SPEC_FILE)
#: Infixes of the temporary siblings `staging` creates next to ``<out>``.
_STAGING_INFIX, _OLD_INFIX = ".tmp-", ".old-"
#: Where ``twolink run`` and ``twolink batch`` write by default (gitignored; ``reports/`` holds
#: the committed reference runs, written only on purpose with ``--out-root reports``).
DEFAULT_ROOT = Path("runs")
#: The owner record inside a staging (or a replaced) directory: what proves it twolink's.
OWNER_FILE = ".twolink-owner.json"

log = logging.getLogger("twolink")


class RunDirError(ValueError):
    """A saved run directory is incomplete or damaged (the message names the file)."""


class OutputDirError(Exception):
    """The output directory cannot be used (exists and is not a previous run, is a file, ...)."""


def default_out_dir(name: str, overrides: Sequence[str] = (), root: str | os.PathLike[str] = DEFAULT_ROOT) -> Path:
    """``<root>/<name>``, or ``<root>/<name>+<8 hex digits>`` for a run with overrides.

    The suffix is a hash of the overrides as given, so a run with overrides never replaces
    the run of the spec as written, and the same overrides go to the same directory.
    """
    root = Path(root)
    if not overrides:
        return root / name
    digest = hashlib.sha256("\n".join(overrides).encode("utf-8")).hexdigest()[:8]
    return root / f"{name}+{digest}"


def is_replaceable(path: Path) -> bool:
    """An existing directory we may replace: empty, or a previous twolink run."""
    try:
        entries = list(path.iterdir())
    except OSError:
        return False
    return not entries or any((path / m).is_file() for m in RUN_MARKERS)


def leftovers(out_dir: str | os.PathLike[str]) -> list[Path]:
    """Staging (``<out>.tmp-*``) and replaced (``<out>.old-*``) siblings of ``out_dir`` left on disk.

    Only a process killed with SIGKILL (or a power cut) leaves them; `staging` removes its own,
    and `clean_stale` those of a dead run.
    """
    out = Path(os.path.abspath(out_dir))
    try:
        siblings = sorted(out.parent.iterdir())
    except OSError:
        return []
    return [p for p in siblings
            if p.name.startswith(out.name + _STAGING_INFIX) or p.name.startswith(out.name + _OLD_INFIX)]


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip() or None
    except OSError:
        return None


def _start_ticks(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot (Linux), None if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat[stat.rindex(")") + 2:].split()[19])  # field 22: starttime
    except (OSError, ValueError, IndexError):
        return None


def _owner_record() -> dict[str, Any]:
    pid = os.getpid()
    return {"program": "twolink", "pid": pid, "start": _start_ticks(pid), "boot_id": _boot_id(),
            "host": socket.gethostname()}


def _write_owner(directory: Path) -> None:
    (directory / OWNER_FILE).write_text(json.dumps(_owner_record()), encoding="utf-8")


def _remove_owner(directory: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.remove(directory / OWNER_FILE)


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return True  # cannot tell: treat as running
    return True


def _owner_state(directory: Path) -> tuple[str, str]:
    """("dead" | "alive" | "unknown", why) for a staging or replaced directory."""
    try:
        rec = json.loads((directory / OWNER_FILE).read_text(encoding="utf-8"))
        pid, host = int(rec["pid"]), rec["host"]
        if rec.get("program") != "twolink":
            raise ValueError("not twolink's")
    except FileNotFoundError:
        return "unknown", f"it has no {OWNER_FILE}"
    except (OSError, ValueError, KeyError, TypeError):
        return "unknown", f"its {OWNER_FILE} cannot be read"
    if host != socket.gethostname():
        return "unknown", f"it was written on host {host}"
    boot = _boot_id()
    if rec.get("boot_id") and boot and rec["boot_id"] != boot:
        return "dead", f"pid {pid} ran before the last reboot"
    if not _pid_running(pid):
        return "dead", f"pid {pid} is no longer running"
    start = _start_ticks(pid)
    if rec.get("start") is not None and start is not None and start != rec["start"]:
        return "dead", f"pid {pid} has since been reused by another process"
    return "alive", f"pid {pid} is still running"


def clean_stale(out_dir: str | os.PathLike[str]) -> list[str]:
    """Remove the staging and replaced siblings of ``out_dir`` left by twolink runs that died.

    Only directories with an owner record whose process is provably gone are touched. When
    ``out_dir`` is missing and a dead run's replaced directory (``<out>.old-*``, a previous
    run) is there, it is renamed back to ``out_dir``. Returns one line per sibling that is
    left on disk (it cannot be identified, belongs to another host, or cannot be removed);
    those lines are also logged as warnings, removals at INFO.
    """
    out = Path(os.path.abspath(out_dir))
    problems: list[str] = []
    if (out / OWNER_FILE).is_file() and _owner_state(out)[0] == "dead":
        _remove_owner(out)  # a run killed while swapping its result in
    for path in leftovers(out):
        if not path.is_dir() or path.is_symlink():
            continue
        state, why = _owner_state(path)
        if state == "alive":
            log.debug("%s: in use (%s)", path, why)
            continue
        if state == "unknown":
            problems.append(f"{path}: left on disk, not removed because it cannot be shown to be a dead "
                            f"twolink run's ({why}); remove it by hand if no run is writing it")
            continue
        if path.name.startswith(out.name + _OLD_INFIX) and not os.path.lexists(out) and is_replaceable(path):
            try:
                os.rename(path, out)
                _remove_owner(out)
            except OSError as err:
                problems.append(f"{path}: cannot be put back as {out} ({err.strerror or err})")
            else:
                log.warning("%s: put back from %s (the run replacing it was killed: %s)", out, path.name, why)
            continue
        shutil.rmtree(path, ignore_errors=True)
        if os.path.lexists(path):
            problems.append(f"{path}: stale directory of a killed run ({why}) cannot be removed; remove it by hand")
        else:
            log.info("removed %s, left by a killed run (%s)", path, why)
    for line in problems:
        log.warning("%s", line)
    return problems


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_INTERRUPT: dict[str, Any] = {"hit": False, "depth": 0, "signal": None}


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a signal arrived that some library swallowed (see below)."""
    if _INTERRUPT["hit"]:
        raise KeyboardInterrupt(_INTERRUPT["signal"] or "interrupted")


@contextmanager
def signals_as_interrupt(*, deferred: bool = False) -> Iterator[Callable[[], bool]]:
    """Turn SIGINT, SIGTERM and SIGHUP into KeyboardInterrupt and remember that one arrived.

    The staging directory is then removed on any of them, and an interrupt that some
    library swallowed (matplotlib and weakref callbacks ignore exceptions) is still noticed
    at the next `raise_if_interrupted` checkpoint and before the result is moved into
    place; one raised inside a C callback (numba compiling, ctypes) is not printed as an
    "Exception ignored" traceback. A second signal does not interrupt the clean-up of the first. A signal the
    process ignores (``nohup``, background jobs) stays ignored. Only in the main thread.
    The interrupt's message is the signal's name, so callers can exit with 128 + its number.

    ``deferred``: the handler only records the signal, and the interrupt is raised at the next
    `raise_if_interrupted`. For a loop that waits on other threads or processes (the worker
    pools, a Dask client): an exception raised at any instruction may leave a lock of theirs
    held, and the clean-up would then wait on it for ever.
    """

    def handler(signum: int, frame: Any) -> None:
        if _INTERRUPT["hit"]:
            return  # already interrupted: let the clean-up finish
        _INTERRUPT["hit"] = True
        _INTERRUPT["signal"] = signal.Signals(signum).name
        if not deferred:
            raise KeyboardInterrupt(_INTERRUPT["signal"])

    def unraisable(info: Any) -> None:
        if _INTERRUPT["hit"] and info.exc_type is not None and issubclass(info.exc_type, KeyboardInterrupt):
            return  # our interrupt, raised inside a C callback (numba's compiler); re-raised at a checkpoint
        previous_hook(info)

    previous = {}
    if _INTERRUPT["depth"] == 0:
        _INTERRUPT["hit"], _INTERRUPT["signal"] = False, None
    _INTERRUPT["depth"] += 1
    previous_hook = sys.unraisablehook
    sys.unraisablehook = unraisable
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, handler)
    try:
        yield lambda: _INTERRUPT["hit"]
    finally:
        _INTERRUPT["depth"] -= 1
        sys.unraisablehook = previous_hook
        for sig, old in previous.items():
            if old is not None:  # None: installed outside Python, cannot be restored from here
                signal.signal(sig, old)


@contextmanager
def staging(out_dir: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary sibling of ``out_dir`` that replaces it atomically when the block succeeds.

    A symbolic link ``out_dir`` is followed: the directory it points to is replaced (under the
    same conditions) and the link stays.

    Raises
    ------
    OutputDirError
        ``out_dir`` exists and is not a directory or not a previous run, or cannot be created.
    """
    out = Path(os.path.abspath(out_dir))
    if out.is_symlink():  # a link to a run directory (reports/latest): replace what it points to
        out = Path(os.path.realpath(out))
        if not out.exists():
            raise OutputDirError(f"{out_dir}: is a symbolic link to {out}, which does not exist")
    if out.parent == out:
        raise OutputDirError(f"{out_dir}: cannot write a run into the filesystem root")
    if out.exists():
        if not out.is_dir():
            raise OutputDirError(f"{out_dir}: exists and is not a directory")
        if not is_replaceable(out):
            raise OutputDirError(
                f"{out_dir}: exists and is not a twolink run directory (no summary.json); "
                "refusing to replace it"
            )
    # The handlers are in place before the staging directory exists, so that no signal can
    # leave it behind; the result is swapped in under them too.
    with signals_as_interrupt() as interrupted:
        clean_stale(out)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f"{out.name}{_STAGING_INFIX}", dir=out.parent))
        except OSError as err:
            raise OutputDirError(f"{out_dir}: cannot create the output directory: {err.strerror or err}") from None
        try:
            _write_owner(tmp)  # first: a SIGKILL from here on leaves a directory a later run can remove
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a run dir gets the usual mode
            yield tmp
            if interrupted():  # an interrupt swallowed inside a callback (e.g. by matplotlib)
                raise KeyboardInterrupt("interrupted")
            # Each directory holds an owner record at every moment a SIGKILL could strike, so a
            # later run can tell what is left of this one (see `clean_stale`).
            old = None
            if out.exists():
                old = out.parent / f"{out.name}{_OLD_INFIX}{uuid.uuid4().hex[:8]}"
                _write_owner(out)
                os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                if old is not None:
                    os.rename(old, out)
                    _remove_owner(out)
                raise
            _remove_owner(out)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
                if os.path.lexists(old):
                    log.warning("%s: the replaced run directory cannot be removed; remove it by hand", old)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def read_run_file(run_dir: str | os.PathLike[str], name: str, reader: Callable[[Path], Any],
                  why_missing: str = "") -> Any:
    """``reader(run_dir / name)``; a missing or unreadable file raises `RunDirError` naming it."""
    path = Path(run_dir) / name
    if not path.is_file():
        raise RunDirError(f"{path}: missing" + (f" ({why_missing})" if why_missing else ""))
    try:
        return reader(path)
    except Exception as err:  # noqa: BLE001 - any damage to a saved file is reported the same way
        raise RunDirError(f"{path}: cannot be read: {type(err).__name__}: {err}") from None


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True, text=True,
            timeout=10, check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def provenance(wall_time: float | None = None, started: datetime | None = None) -> dict[str, Any]:
    """Versions of twolink, Python and the numeric packages, the git commit, wall time and UTC time."""
    commit = _git("rev-parse", "HEAD") or None
    dirty = None
    if commit:
        # The code's state, not the outputs': regenerating the committed reports/ (or a run
        # into runs/) must not mark the runs after the first as made from a dirty checkout.
        status = _git("status", "--porcelain", "--untracked-files=no", "--", ":/",
                      ":(exclude,top)reports", ":(exclude,top)runs")
        dirty = None if status is None else bool(status)
    packages = {}
    for name in PROVENANCE_PACKAGES:
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = None
    return {
        "twolink": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "packages": packages,
        "wall_time_s": None if wall_time is None else round(float(wall_time), 3),
        "timestamp_utc": (started or datetime.now(timezone.utc)).isoformat(timespec="seconds"),
    }
