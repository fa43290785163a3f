"""Bounded on-disk caches: old versions' directories of the numba cache (and the map point cache) are pruned.

Both caches keep one directory per version of the code (the numba cache
``<numba cache>/<16 hex digits>`` per hash of the compiled sources, `twolink.model.jit.cache_dir`;
the point cache ``<cache>/<twolink version>+<16 hex digits>`` per code version,
`twolink.experiment.points.prune_point_cache`), and a directory of another version is never
read again by this code. The policy (`prune_versions`), applied when
the current version's directory does not exist yet (the first run of new code, so the
check costs one ``stat`` otherwise):

* the directories of other versions not written to for `MAX_AGE_DAYS` days are removed;
* of the rest, the `KEEP` most recently written are kept (switching between a few checkouts
  does not recompile); older ones are removed too once they have not been written to for
  `MIN_AGE_DAYS` (a directory another process may be compiling into right now stays);
* the current version's directory is never removed, nor anything whose name is not a version
  directory's or that holds a file the cache would not have written (a ``NUMBA_CACHE_DIR``
  shared with other programs is safe), and a failure to remove is ignored: pruning never
  fails a run.
"""

from __future__ import annotations

import os
import re
import shutil
import time
from collections.abc import Iterable
from pathlib import Path

__all__ = ["KEEP", "MAX_AGE_DAYS", "MIN_AGE_DAYS", "prune_numba_cache", "prune_versions"]

#: Other versions' directories not written to for this many days are removed.
MAX_AGE_DAYS = 30.0
#: At most this many other versions' directories are kept (the most recently written) ...
KEEP = 4
#: ... unless written to within this many days.
MIN_AGE_DAYS = 1.0

_NUMBA_VERSION = re.compile(r"[0-9a-f]{16}")
_NUMBA_FILES = (".nbi", ".nbc")


def _last_written(directory: Path, suffixes: tuple[str, ...]) -> float | None:
    """Newest modification time [s since the epoch] under ``directory``; None if a file is not the cache's."""
    newest = directory.stat().st_mtime
    for root, _, files in os.walk(directory):
        for name in files:
            if not name.endswith(suffixes) and not name.startswith(".tmp-"):
                return None
            newest = max(newest, os.stat(os.path.join(root, name)).st_mtime)
    return newest


def prune_versions(
    parent: str | os.PathLike[str], current: str, *, pattern: re.Pattern[str], suffixes: tuple[str, ...],
    max_age_days: float = MAX_AGE_DAYS, keep: int = KEEP, min_age_days: float = MIN_AGE_DAYS,
    now: float | None = None,
) -> list[Path]:
    """Remove the version directories of ``parent`` other than ``current`` that the policy drops.

    Version directories are those whose name matches ``pattern`` and whose files all end with
    one of ``suffixes``. Returns the directories removed. Never raises ``OSError``.
    """
    now = time.time() if now is None else now
    candidates: list[tuple[float, Path]] = []
    try:
        entries: Iterable[Path] = list(Path(parent).iterdir())
    except OSError:
        return []
    for path in entries:
        if path.name == current or not pattern.fullmatch(path.name):
            continue
        try:
            if not path.is_dir() or path.is_symlink():
                continue
            written = _last_written(path, suffixes)
        except OSError:
            continue
        if written is not None:
            candidates.append((written, path))
    candidates.sort(reverse=True)  # most recently written first
    removed = []
    for rank, (written, path) in enumerate(candidates):
        age = now - written
        if age > max_age_days * 86400.0 or (rank >= keep and age > min_age_days * 86400.0):
            try:
                shutil.rmtree(path)
            except OSError:
                continue
            removed.append(path)
    return removed


def prune_numba_cache(directory: str | os.PathLike[str] | None = None) -> list[Path]:
    """Prune the numba cache beside ``directory`` (default `twolink.model.jit.cache_dir`) if it is new.

    Call it before the first compile of a process: where ``directory`` exists, nothing is done.
    """
    if directory is None:
        from ..model.jit import cache_dir

        directory = cache_dir()
    current = Path(directory)
    try:
        if current.exists():
            return []
    except OSError:
        return []
    return prune_versions(current.parent, current.name, pattern=_NUMBA_VERSION, suffixes=_NUMBA_FILES)
