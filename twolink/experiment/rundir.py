"""The run directory on disk: atomic staging and replacement, run records, signals, leftovers, provenance.

Every run (and every point of a sweep) is written into a temporary sibling ``<out>.tmp-XXXX``
(`staging`). Only when everything has been written is ``<out>`` replaced: the old one is
renamed to ``<out>.old-XXXXXXXX``, the new one renamed in, the old one deleted. On any
error, KeyboardInterrupt or SIGINT/SIGTERM/SIGHUP (see `signals_as_interrupt`) the staging
directory is removed and a previous ``<out>`` is left as it was; a signal once the new ``<out>``
is in place is ignored (the run is done).

What may be replaced: twolink removes only what it provably wrote. Every run directory it
makes (a run, each child run of a sweep, each run of a batch) holds a run record,
``.twolink-run.json`` (`RUN_RECORD`: program, record format, twolink version, a random run
id, and the SHA-256 of every file twolink wrote into the directory, its child runs' included),
written last (`write_run_record`). An existing ``<out>`` is replaced only when it is empty, or
when every entry in it is a file its record lists with the content recorded (a file may be
missing: deleting loses nothing), checked before the run and again once it has been renamed
away, just before the new one goes in (`replace_refusal`; refused then, it is renamed back). A directory without a record, made by twolink before records existed
(such as the committed ``reports/*``), is replaced only when it holds twolink's
``summary.json`` (with its ``provenance`` and the ``spec_hash`` of the ``spec.yaml`` beside it), that ``spec.yaml`` and nothing but
files that twolink wrote then (`LEGACY_RUN_FILES`, and ``points/<point>/`` holding only such
files). Anything else (a project that has a ``spec.yaml``, a run directory a file was added
to or edited in, a symbolic link inside it, the current directory or one containing it, a
directory that cannot be written) is refused with `OutputDirError`, whose message names the
directory and the entry that decided it. The record guards against accidents, not against
someone who can write the directory (who could delete its files anyway).

`replace_files` writes files into an existing run directory (``twolink report``'s report and
figures) the same way: into a staging directory inside it, then renamed onto their names, so
that a file replaced by a symbolic link is replaced, never written through.

A process killed with SIGKILL (or by the out-of-memory killer) cannot clean up, so each
staging directory, and each replaced directory while it is being deleted, holds an owner
record (``.twolink-owner.json``: pid, process start time, boot id, host). Before staging,
`clean_stale` removes the siblings of ``<out>`` whose owner is provably dead (same host, and
another boot, or no such process, or a process started at another time); one that replaced
``<out>`` and never finished is put back when ``<out>`` is missing. What it removes is
logged at INFO on the ``twolink`` logger (shown with ``-v``); what it cannot remove or
cannot identify, and a replaced directory that cannot be deleted, at WARNING.

`read_run_file` reads one file of a saved run and turns any damage into a `RunDirError`
naming the file; `child_run_dir` is the one check of a child run's directory named in a saved
file (a plain relative path inside the run, through no symbolic link); `provenance` is what ``summary.json`` records about the code that ran.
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
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from .._version import __version__

__all__ = [
    "RunDirError",
    "OutputDirError",
    "SPEC_FILE",
    "SUMMARY_FILE",
    "REPORT_FILE",
    "RUN_MARKERS",
    "PROVENANCE_PACKAGES",
    "DEFAULT_ROOT",
    "NAME_MAX",
    "default_out_dir",
    "is_replaceable",
    "replace_refusal",
    "RUN_RECORD",
    "LEGACY_RUN_FILES",
    "write_run_record",
    "update_run_record",
    "replace_files",
    "leftovers",
    "clean_stale",
    "OWNER_FILE",
    "signals_as_interrupt",
    "raise_if_interrupted",
    "staging",
    "read_run_file",
    "child_run_dir",
    "provenance",
]

#: Package versions recorded in the provenance (distribution names).
PROVENANCE_PACKAGES = ("numpy", "scipy", "pydantic", "rerun-sdk", "matplotlib", "pyarrow")
#: The files every run directory has (the report only with ``outputs.report``); a kind adds its own.
SPEC_FILE, SUMMARY_FILE, REPORT_FILE = "spec.yaml", "summary.json", "report.md"
#: Files every complete run directory holds (a directory is replaced only as `replace_refusal` allows).
RUN_MARKERS = (SUMMARY_FILE, SPEC_FILE)
#: The run record twolink writes last into every run directory it makes: what proves it twolink's.
RUN_RECORD = ".twolink-run.json"
_RECORD_FORMAT = 1
#: The files twolink wrote into a run directory before it wrote run records (0.1.0 and earlier):
#: a directory without a record is replaced only when it holds nothing else (see `replace_refusal`).
#: A history, not a list to extend: a new output is covered by the record.
LEGACY_RUN_FILES = frozenset({
    SPEC_FILE, SUMMARY_FILE, REPORT_FILE, "events.json", "trajectory.parquet", "recording.rrd",
    "forces.parquet", "sweep.json", "sweep.csv", "gait.json", "map.parquet", "error.txt",
    "configuration.png", "frames.png", "forces_time.png", "forces.png", "sweep.png", "gait_motion.png",
    "per_hop.png", "search.png", "return_map.png", "outcome_map.png", "metric_maps.png",
})
#: Where a legacy run directory holds its child runs (a sweep's ``points/<i>-<value>/``).
_LEGACY_CHILDREN = "points"
#: Infixes of the temporary siblings `staging` creates next to ``<out>``.
_STAGING_INFIX, _OLD_INFIX = ".tmp-", ".old-"
#: Prefix of the staging directory `replace_files` makes inside a run directory.
_FILES_PREFIX = ".twolink-files.tmp-"
#: Where ``twolink run`` and ``twolink batch`` write by default (gitignored; ``reports/`` holds
#: the committed reference runs, written only on purpose with ``--out-root reports``).
DEFAULT_ROOT = Path("runs")
#: The owner record inside a staging (or a replaced) directory: what proves it twolink's.
OWNER_FILE = ".twolink-owner.json"

log = logging.getLogger("twolink")


class RunDirError(ValueError):
    """A saved run directory is incomplete or damaged (the message names the file)."""


class OutputDirError(Exception):
    """The output directory cannot be used (holds what twolink did not write, is a file, ...)."""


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
    """An existing directory we may replace: empty, or a run directory twolink wrote (`replace_refusal`)."""
    return replace_refusal(path) is None


def _sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a regular file, read without following a symbolic link."""
    digest = hashlib.sha256()
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    with open(fd, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _tree(directory: Path, prefix: str = "",
          prune: Callable[[str, os.DirEntry[str]], bool] | None = None) -> Iterator[tuple[str, os.DirEntry[str]]]:
    """Every entry below ``directory`` as (path relative to it, with ``/``; entry), sorted, top
    down, without following symbolic links; entries ``prune`` is true of are left out with
    what is below them."""
    with os.scandir(directory) as it:
        entries = sorted(it, key=lambda e: e.name)
    for entry in entries:
        rel = prefix + entry.name
        if prune is not None and prune(rel, entry):
            continue
        yield rel, entry
        if entry.is_dir(follow_symlinks=False):
            yield from _tree(Path(entry.path), rel + "/", prune)


def _bookkeeping(rel: str, entry: os.DirEntry[str]) -> bool:
    """Entries at the top of a run directory that are twolink's bookkeeping, not its outputs:
    the run record, an owner record (a run swapping the directory out), the staging directory
    of a `replace_files` whose process is gone."""
    if "/" in rel:
        return False
    if rel == RUN_RECORD:
        return entry.is_file(follow_symlinks=False) and _read_record(Path(entry.path).parent) is not None
    if rel == OWNER_FILE:
        try:
            return entry.is_file(follow_symlinks=False) and bool(_read_owner(Path(entry.path).parent))
        except (OSError, ValueError):
            return False
    return (rel.startswith(_FILES_PREFIX) and entry.is_dir(follow_symlinks=False)
            and _owner_state(Path(entry.path))[0] == "dead")


def _write_file(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a new file beside it renamed onto it (a link there is replaced)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{_STAGING_INFIX}", dir=path.parent)
    try:
        with open(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def _record_text(record: Mapping[str, Any]) -> str:
    return json.dumps(record, indent=1, sort_keys=True) + "\n"


def write_run_record(directory: str | os.PathLike[str]) -> None:
    """Write ``directory``'s run record (`RUN_RECORD`): program, format, version, a new run id and
    the SHA-256 of every regular file below it (child runs' records included), its own
    bookkeeping aside. Called last, when everything else has been written."""
    directory = Path(directory)
    files = {rel: _sha256(entry.path) for rel, entry in _tree(directory, prune=_bookkeeping)
             if entry.is_file(follow_symlinks=False)}
    record = {"program": "twolink", "format": _RECORD_FORMAT, "version": __version__,
              "run_id": uuid.uuid4().hex, "files": files}
    _write_file(directory / RUN_RECORD, _record_text(record))


def _read_record(directory: Path) -> dict[str, Any] | None:
    """The run record of ``directory`` when it is a regular file and twolink's record, else None."""
    path = directory / RUN_RECORD
    try:
        if path.is_symlink():
            return None
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    files = rec.get("files") if isinstance(rec, dict) else None
    if (not isinstance(files, dict) or rec.get("program") != "twolink" or rec.get("format") != _RECORD_FORMAT
            or not isinstance(rec.get("version"), str) or not isinstance(rec.get("run_id"), str)
            or not all(_plain_relative(k) and isinstance(v, str) for k, v in files.items())):
        return None
    return rec


def update_run_record(directory: str | os.PathLike[str], written: Iterable[str] = (),
                      staged: str | os.PathLike[str] | None = None) -> bool:
    """Record the new content of the files twolink rewrote in ``directory`` (``twolink report``).

    ``written``: files already rewritten there (paths relative to it); ``staged``: a
    `replace_files` staging directory whose files are about to be renamed into ``directory``,
    recorded with their content there; the record is then written into ``staged`` (renamed in
    with them, after them) instead of ``directory``. Every other entry stays as recorded, so a
    file someone else added is still not twolink's. Returns False (and writes nothing) when
    the directory has no valid run record (a run made before records existed).
    """
    directory = Path(directory)
    rec = _read_record(directory)
    if rec is None:
        return False
    for rel in written:
        rec["files"][rel] = _sha256(directory / rel)
    if staged is not None:
        for rel, entry in _tree(Path(staged), prune=_bookkeeping):
            if entry.is_file(follow_symlinks=False):
                rec["files"][rel] = _sha256(entry.path)
    _write_file(Path(staged or directory) / RUN_RECORD, _record_text(rec))
    return True


def _spec_hash(path: Path) -> str | None:
    """The spec_hash of the spec file ``path``, None when it is not a valid spec."""
    from .loader import load_spec  # the spec loader (pydantic) only for a directory without a record

    try:
        return load_spec(path).spec_hash()
    except Exception:  # noqa: BLE001 - whatever the loader makes of it, it is not a twolink spec
        return None


def _legacy_refusal(path: Path, entries: Sequence[os.DirEntry[str]]) -> str | None:
    """`replace_refusal` for a directory without a run record (see the module docstring)."""
    summary = path / SUMMARY_FILE
    if not summary.is_file() or summary.is_symlink():
        return f"is not a twolink run directory (no {SUMMARY_FILE})"
    try:
        saved = json.loads(summary.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        saved = None
    if not (isinstance(saved, dict) and isinstance(saved.get("spec_hash"), str)
            and isinstance(saved.get("provenance"), dict) and "twolink" in saved["provenance"]):
        return f"is not a twolink run directory (its {SUMMARY_FILE} was not written by twolink)"
    spec_file = path / SPEC_FILE
    if not spec_file.is_file() or spec_file.is_symlink():
        return f"is not a twolink run directory (no {SPEC_FILE})"
    if _spec_hash(spec_file) != saved["spec_hash"]:
        return (f"is not a twolink run directory (its {SUMMARY_FILE}'s spec_hash is not that of the "
                f"{SPEC_FILE} beside it)")
    for entry in entries:
        if _bookkeeping(entry.name, entry):
            continue
        if entry.is_file(follow_symlinks=False) and entry.name in LEGACY_RUN_FILES:
            continue
        if entry.name == _LEGACY_CHILDREN and entry.is_dir(follow_symlinks=False):
            for rel, child in _tree(Path(entry.path), entry.name + "/"):
                depth = rel.count("/")
                if not (depth == 1 and child.is_dir(follow_symlinks=False)
                        or depth == 2 and child.is_file(follow_symlinks=False) and child.name in LEGACY_RUN_FILES):
                    return _foreign(rel, child, f"no {RUN_RECORD}")
            continue
        return _foreign(entry.name, entry, f"no {RUN_RECORD}")
    return None


def _foreign(rel: str, entry: os.DirEntry[str], why: str) -> str:
    what = "a symbolic link" if entry.is_symlink() else "a directory" if entry.is_dir() else "a file"
    return f"holds {rel}, {what} twolink did not write ({why})"


def replace_refusal(path: str | os.PathLike[str]) -> str | None:
    """Why the existing directory ``path`` must not be replaced, or None when it may be.

    It may when it is empty or holds only what twolink wrote there: every entry is a file
    its run record lists with the recorded SHA-256, or a directory on the way to one
    (without a record: see `LEGACY_RUN_FILES`). The reason reads after "<path>: exists and".
    """
    path = Path(path)
    try:
        with os.scandir(path) as it:
            entries = sorted(it, key=lambda e: e.name)
    except OSError as err:
        return f"cannot be read ({err.strerror or err})"
    if all(_bookkeeping(entry.name, entry) for entry in entries):  # empty (`staging` may have put its owner record in)
        return None
    if not os.path.lexists(path / RUN_RECORD):
        return _legacy_refusal(path, entries)
    rec = _read_record(path)
    if rec is None:
        return f"is not a twolink run directory (its {RUN_RECORD} is not a twolink run record)"
    files: dict[str, str] = rec["files"]
    dirs = {rel.rsplit("/", i)[0] for rel in files for i in range(1, rel.count("/") + 1)}
    try:
        for rel, entry in _tree(path, prune=_bookkeeping):
            if entry.is_symlink() or not (entry.is_file(follow_symlinks=False) and rel in files
                                          or entry.is_dir(follow_symlinks=False) and rel in dirs):
                return _foreign(rel, entry, f"{RUN_RECORD} does not list it")
            if entry.is_file(follow_symlinks=False) and _sha256(entry.path) != files[rel]:
                return f"holds {rel}, changed since twolink wrote it ({RUN_RECORD} has another SHA-256)"
    except OSError as err:
        return f"cannot be read ({err.filename or path}: {err.strerror or err})"
    return None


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
    """Create ``directory``'s owner record; one already there (or a link there) is never
    written through: FileExistsError."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(directory / OWNER_FILE, flags, 0o666)
    with open(fd, "w", encoding="utf-8") as f:
        f.write(json.dumps(_owner_record()))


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


def _read_owner(directory: Path) -> dict[str, Any]:
    """``directory``'s owner record; FileNotFoundError when there is none, ValueError (or
    OSError) when it is not a twolink owner record (a link, not JSON, another program's)."""
    path = directory / OWNER_FILE
    if path.is_symlink():
        raise ValueError(f"{OWNER_FILE} is a symbolic link")
    rec = json.loads(path.read_text(encoding="utf-8"))
    if not (isinstance(rec, dict) and rec.get("program") == "twolink" and isinstance(rec.get("host"), str)
            and isinstance(rec.get("pid"), int) and not isinstance(rec.get("pid"), bool)):
        raise ValueError("not twolink's")
    return rec


def _owner_state(directory: Path) -> tuple[str, str]:
    """("dead" | "alive" | "unknown", why) for a staging or replaced directory."""
    try:
        rec = _read_owner(directory)
        pid, host = rec["pid"], rec["host"]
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
        # A dead run's replaced directory (its owner record was written just before it was
        # renamed away): put back, which loses nothing, whatever it holds.
        if path.name.startswith(out.name + _OLD_INFIX) and not os.path.lexists(out):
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
def signals_as_interrupt(*, deferred: bool = False) -> Iterator[Callable[[], str | None]]:
    """Turn SIGINT, SIGTERM and SIGHUP into KeyboardInterrupt and remember that one arrived.

    The staging directory is then removed on any of them, and an interrupt that some
    library swallowed (matplotlib and weakref callbacks ignore exceptions) is still noticed
    at the next `raise_if_interrupted` checkpoint and before the result is moved into
    place; one raised inside a C callback (numba compiling, ctypes) is not printed as an
    "Exception ignored" traceback. A second signal does not interrupt the clean-up of the first. A signal the
    process ignores (``nohup``, background jobs) stays ignored. Only in the main thread
    (elsewhere it installs nothing and leaves the main thread's record alone). The interrupt's
    message is the signal's name, so callers can exit with 128 + its number.

    Yields a function returning the name of the signal that arrived (None if none did); after
    the block, the name of one that arrived before the handlers were restored. When the
    outermost such block ends, the record is cleared: a later run in the same process (a
    notebook) starts uninterrupted.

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

    if threading.current_thread() is not threading.main_thread():
        # Signals are delivered to the main thread only: nothing to install, and the flag is the
        # main thread's (a run in a thread must not clear a signal it recorded).
        yield lambda: _INTERRUPT["signal"] if _INTERRUPT["hit"] else None
        return
    previous = {}
    if _INTERRUPT["depth"] == 0:
        _INTERRUPT["hit"], _INTERRUPT["signal"] = False, None
    _INTERRUPT["depth"] += 1
    previous_hook = sys.unraisablehook
    sys.unraisablehook = unraisable
    for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
            previous[sig] = signal.signal(sig, handler)
    after: list[str | None] = []
    try:
        yield lambda: after[0] if after else _INTERRUPT["signal"] if _INTERRUPT["hit"] else None
    finally:
        for sig, old in previous.items():
            if old is not None:  # None: installed outside Python, cannot be restored from here
                signal.signal(sig, old)
        sys.unraisablehook = previous_hook
        after.append(_INTERRUPT["signal"] if _INTERRUPT["hit"] else None)
        _INTERRUPT["depth"] -= 1
        if _INTERRUPT["depth"] == 0:  # nothing is left to notice it: a later run starts clean
            _INTERRUPT["hit"], _INTERRUPT["signal"] = False, None


#: Longest file name [bytes] (Linux's NAME_MAX, that of ext4, XFS, btrfs, tmpfs ...).
NAME_MAX = 255
#: What `staging` adds to ``<out>``'s name for its siblings (``.tmp-`` + 8 characters of mkdtemp, ``.old-`` + 8 hex).
_SIBLING_SUFFIX = len(_STAGING_INFIX) + 8


def _check_name_lengths(out: Path, out_dir: str | os.PathLike[str]) -> None:
    """Refuse an output path with a component longer than `NAME_MAX` bytes, or a last component
    that would be once `staging` suffixes it (bytes, not characters: ``é`` is two)."""
    *parents, last = out.parts[1:] or [""]
    for part in parents:
        if len(os.fsencode(part)) > NAME_MAX:
            raise OutputDirError(f"{out_dir}: the component {part[:12]}... is {len(os.fsencode(part))} bytes; "
                                 f"a file name has at most {NAME_MAX}")
    size, limit = len(os.fsencode(last)), NAME_MAX - _SIBLING_SUFFIX
    if size > limit:
        raise OutputDirError(f"{out_dir}: the name is {size} bytes; at most {limit}, so that the staging directory "
                             f"(the name + {_STAGING_INFIX}XXXXXXXX) fits in a file name ({NAME_MAX} bytes)")


def _check_name_infixes(out: Path, out_dir: str | os.PathLike[str]) -> None:
    """Refuse an output directory named like a staging sibling (``a.tmp-b`` would be taken for
    one of ``a``'s by `clean_stale` and `leftovers`)."""
    for infix in (_STAGING_INFIX, _OLD_INFIX):
        if infix in out.name:
            raise OutputDirError(f"{out_dir}: the name {out.name!r} holds {infix!r}, which twolink keeps for the "
                                 f"temporary directories it makes beside a run directory; choose another name")


def _check_target(out: Path, out_dir: str | os.PathLike[str]) -> None:
    """Raise `OutputDirError` unless the existing ``out`` may be replaced by a run (see the module docstring)."""
    if not out.is_dir():
        raise OutputDirError(f"{out_dir}: exists and is not a directory")
    try:
        cwd = os.path.realpath(os.getcwd())
    except OSError:  # the current directory was deleted: it is not inside ``out``
        cwd = None
    real = os.path.realpath(out)
    if cwd == real:
        raise OutputDirError(f"{out_dir}: is the current directory; refusing to replace it")
    if cwd is not None and cwd.startswith(real.rstrip(os.sep) + os.sep):
        raise OutputDirError(f"{out_dir}: contains the current directory ({cwd}); refusing to replace it")
    why = replace_refusal(out)
    if why is not None:
        raise OutputDirError(f"{out_dir}: exists and {why}; refusing to replace it")
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputDirError(f"{out_dir}: exists and cannot be written (permission denied); refusing to replace it")


@contextmanager
def staging(out_dir: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary sibling of ``out_dir`` that replaces it atomically when the block succeeds.

    The block writes the run into the directory it is given; its run record (`RUN_RECORD`) is
    written after the block. An existing ``out_dir`` is replaced only when `replace_refusal`
    allows it, checked before the block and again once renamed away (put back if refused); never the current directory
    or one that contains it. A symbolic link ``out_dir`` is followed: the directory it points to
    is replaced (under the same conditions) and the link stays.

    Raises
    ------
    OutputDirError
        ``out_dir`` exists and is not a directory, or holds anything twolink did not write, or
        cannot be written, created or replaced (the message names it and why).
    """
    out = Path(os.path.abspath(out_dir))
    _check_name_lengths(out, out_dir)
    _check_name_infixes(out, out_dir)
    if out.is_symlink():  # a link to a run directory (reports/latest): replace what it points to
        out = Path(os.path.realpath(out))
        if not out.exists():
            raise OutputDirError(f"{out_dir}: is a symbolic link to {out}, which does not exist")
        _check_name_infixes(out, out_dir)
    if out.parent == out:
        raise OutputDirError(f"{out_dir}: cannot write a run into the filesystem root")
    if os.path.lexists(out):
        _check_target(out, out_dir)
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
            write_run_record(tmp)
            # A signal during the swap is only recorded: it interrupts the run if it came before
            # the new result was renamed in, and is ignored once it is in place (deleting the
            # replaced run then finishes).
            with signals_as_interrupt(deferred=True) as signalled:
                # Each directory holds an owner record at every moment a SIGKILL could strike, so a
                # later run can tell what is left of this one (see `clean_stale`).
                old = None
                if os.path.lexists(out):
                    old = out.parent / f"{out.name}{_OLD_INFIX}{uuid.uuid4().hex[:8]}"
                    try:
                        _write_owner(out)
                    except OSError as err:  # FileExistsError: another run is swapping it, or a link was put there
                        raise OutputDirError(f"{out_dir}: cannot be replaced: {err.strerror or err}") from None
                    try:
                        os.rename(out, old)
                    except OSError as err:
                        with contextlib.suppress(OSError):
                            _remove_owner(out)
                        raise OutputDirError(f"{out_dir}: cannot be replaced: {err.strerror or err}") from None
                    # Checked again now that it is out of the way: something may have been put there
                    # during the run, and nothing written into ``out`` by name from here on is lost.
                    try:
                        _check_target(old, out_dir)
                    except OutputDirError:
                        try:
                            os.rename(old, out)
                        except OSError as err:  # something took its place: keep it, unowned, for the user
                            _remove_owner(old)
                            raise OutputDirError(f"{out_dir}: was changed during the run and cannot be put back "
                                                 f"({err.strerror or err}); it is now {old}") from None
                        _remove_owner(out)
                        raise
                try:
                    if signalled():  # before the point of no return: interrupted, ``out`` stays as it was
                        raise KeyboardInterrupt(signalled())
                    os.rename(tmp, out)
                except BaseException as exc:
                    if old is not None:
                        os.rename(old, out)
                        _remove_owner(out)
                    if isinstance(exc, OSError):
                        raise OutputDirError(f"{out_dir}: cannot be replaced: {exc.strerror or exc}") from None
                    raise
                _remove_owner(out)
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
                    if os.path.lexists(old):
                        log.warning("%s: the replaced run directory cannot be removed; remove it by hand", old)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def replace_files(directory: str | os.PathLike[str], write: Callable[[Path], Any],
                  last: Sequence[str] = (REPORT_FILE, RUN_RECORD)) -> list[str]:
    """Write files into an existing run directory by staging and rename (``twolink report``).

    ``write(tmp)`` writes them into a new staging directory inside ``directory`` (with an
    owner record, like `staging`'s); when it returns they are renamed onto the same names in
    ``directory``, the names in ``last`` last (the report after the figures it shows, the run
    record after all: see `update_run_record`). A
    symbolic link at one of the names is replaced, never followed. On any error or signal
    the staging directory is removed; files already renamed in are whole. Staging
    directories of killed processes left inside ``directory`` are removed first. Returns the
    names written.

    Raises
    ------
    RunDirError
        The files cannot be written or renamed into ``directory`` (the message names the path).
    """
    directory = Path(directory)
    with signals_as_interrupt() as interrupted:
        stale: list[Path] = []
        with contextlib.suppress(OSError), os.scandir(directory) as it:
            stale = [Path(e.path) for e in it if e.name.startswith(_FILES_PREFIX) and _bookkeeping(e.name, e)]
        for path in stale:
            shutil.rmtree(path, ignore_errors=True)
        try:
            tmp = Path(tempfile.mkdtemp(prefix=_FILES_PREFIX, dir=directory))
        except OSError as err:
            raise RunDirError(f"{directory}: cannot be written: {err.strerror or err}") from None
        try:
            _write_owner(tmp)
            write(tmp)
            if interrupted():
                raise KeyboardInterrupt("interrupted")
            with os.scandir(tmp) as it:
                made = sorted((e.name for e in it if e.name != OWNER_FILE),
                              key=lambda name: (name in last, last.index(name) if name in last else 0, name))
            for name in made:
                try:
                    os.replace(tmp / name, directory / name)
                except OSError as err:
                    raise RunDirError(f"{directory / name}: cannot be written: {err.strerror or err}") from None
            return made
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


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


def _plain_relative(entry: Any) -> bool:
    """``entry`` is a string naming a path of plain names strictly inside a directory: not
    empty, not absolute, no empty, ``.`` or ``..`` part, no backslash, no control character."""
    if not isinstance(entry, str):
        return False
    parts = entry.split("/")
    return not (not entry or entry.startswith("/") or "\\" in entry or not entry.isprintable()
                or any(part in ("", ".", "..") for part in parts))


def child_run_dir(run_dir: str | os.PathLike[str], entry: Any, file: str) -> Path:
    """``run_dir / entry`` for the directory of a child run that the saved run's ``file`` names.

    A child is a relative path of plain names strictly inside the run (``points/3-0.5``). An
    entry that is not such a path (not a string, empty, absolute, with an empty, ``.`` or
    ``..`` part, a backslash or a control character), or that passes through a symbolic link,
    could point ``twolink report`` at another run's directory or at the run itself (a
    recursion without end): it raises `RunDirError` naming ``file`` and the entry.
    """
    where = Path(run_dir) / file
    if not _plain_relative(entry):
        raise RunDirError(f"{where}: child run directory {entry!r} is not a plain relative path inside "
                          f"the run directory (such as points/0-1.5); refusing it")
    path = Path(run_dir)
    for part in entry.split("/"):
        path = path / part
        if path.is_symlink():
            raise RunDirError(f"{where}: child run directory {entry!r} passes through the symbolic link "
                              f"{path}; refusing it")
    return path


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
