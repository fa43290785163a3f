"""The run directory on disk: atomic staging and replacement, signals, leftovers, provenance.

Every run (and every point of a sweep) is written into a temporary sibling ``<out>.tmp-XXXX``
(`staging`). Only when everything has been written is ``<out>`` replaced: the old one is
renamed to ``<out>.old-XXXXXXXX``, the new one renamed in, the old one deleted. On any
error, KeyboardInterrupt or SIGINT/SIGTERM/SIGHUP (see `signals_as_interrupt`) the staging
directory is removed and a previous ``<out>`` is left as it was. An existing ``<out>`` is
replaced only when it is empty or a previous run (it holds ``summary.json`` or ``spec.yaml``).

`read_run_file` reads one file of a saved run and turns any damage into a `RunDirError`
naming the file; `provenance` is what ``summary.json`` records about the code that ran.
Nothing else in twolink decides where a run's directory goes or how it is swapped in.
"""

from __future__ import annotations

import os
import platform
import shutil
import signal
import subprocess
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterator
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
    "is_replaceable",
    "leftovers",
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


class RunDirError(ValueError):
    """A saved run directory is incomplete or damaged (the message names the file)."""


class OutputDirError(Exception):
    """The output directory cannot be used (exists and is not a previous run, is a file, ...)."""


def is_replaceable(path: Path) -> bool:
    """An existing directory we may replace: empty, or a previous twolink run."""
    try:
        entries = list(path.iterdir())
    except OSError:
        return False
    return not entries or any((path / m).is_file() for m in RUN_MARKERS)


def leftovers(out_dir: str | os.PathLike[str]) -> list[Path]:
    """Staging (``<out>.tmp-*``) and replaced (``<out>.old-*``) siblings of ``out_dir`` left on disk.

    Only a process killed with SIGKILL (or a power cut) leaves them; `staging` removes its own.
    """
    out = Path(os.path.abspath(out_dir))
    try:
        siblings = sorted(out.parent.iterdir())
    except OSError:
        return []
    return [p for p in siblings
            if p.name.startswith(out.name + _STAGING_INFIX) or p.name.startswith(out.name + _OLD_INFIX)]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_INTERRUPT = {"hit": False, "depth": 0}


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a signal arrived that some library swallowed (see below)."""
    if _INTERRUPT["hit"]:
        raise KeyboardInterrupt("interrupted")


@contextmanager
def signals_as_interrupt() -> Iterator[Callable[[], bool]]:
    """Turn SIGINT, SIGTERM and SIGHUP into KeyboardInterrupt and remember that one arrived.

    The staging directory is then removed on any of them, and an interrupt that some
    library swallowed (matplotlib and weakref callbacks ignore exceptions) is still noticed
    at the next `raise_if_interrupted` checkpoint and before the result is moved into
    place. A second signal does not interrupt the clean-up of the first. A signal the
    process ignores (``nohup``, background jobs) stays ignored. Only in the main thread.
    The interrupt's message is the signal's name, so callers can exit with 128 + its number.
    """

    def handler(signum: int, frame: Any) -> None:
        if _INTERRUPT["hit"]:
            return  # already interrupted: let the clean-up finish
        _INTERRUPT["hit"] = True
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {}
    if _INTERRUPT["depth"] == 0:
        _INTERRUPT["hit"] = False
    _INTERRUPT["depth"] += 1
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, handler)
    try:
        yield lambda: _INTERRUPT["hit"]
    finally:
        _INTERRUPT["depth"] -= 1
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
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f"{out.name}{_STAGING_INFIX}", dir=out.parent))
        except OSError as err:
            raise OutputDirError(f"{out_dir}: cannot create the output directory: {err.strerror or err}") from None
        try:
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a run dir gets the usual mode
            yield tmp
            if interrupted():  # an interrupt swallowed inside a callback (e.g. by matplotlib)
                raise KeyboardInterrupt("interrupted")
            old = None
            if out.exists():
                old = out.parent / f"{out.name}{_OLD_INFIX}{uuid.uuid4().hex[:8]}"
                os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                if old is not None:
                    os.rename(old, out)
                raise
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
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
        status = _git("status", "--porcelain", "--untracked-files=no")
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
