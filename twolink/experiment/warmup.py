"""twolink's compiled code made ready once, before a pool of worker processes starts.

Every worker of ``twolink batch --jobs N`` and of a map's local pool runs the compiled
integrator. With an empty numba cache (a fresh install, or sources just edited: the cache
directory is named by their hash, see `twolink.model.jit.cache_dir`) each worker would
compile the same kernels at the same time, N times the CPU of one compile (~10 s each).
`warm_before_workers` compiles them once in the parent instead, so the workers load them
from the cache. With a warm cache it only looks for two index files (warming up would cost
~0.25 s of loading and a short drop simulation).
"""

from __future__ import annotations

import logging
from pathlib import Path

__all__ = ["compiled_cache_is_warm", "prune_compiled_cache", "warm_before_workers"]

_log = logging.getLogger("twolink")

#: Index files numba writes for the compiled integrator and the torque law (``<module>.<function>-<line>.pyXY.nbi``).
_WARM_MARKERS = ("compiled.phase_advance-*.nbi", "laws._torque_law-*.nbi")


def compiled_cache_is_warm(directory: str | Path) -> bool:
    """True when numba's cache ``directory`` holds the integrator's and the torque law's index files."""
    root = Path(directory)
    try:
        return root.is_dir() and all(next(root.rglob(pattern), None) is not None for pattern in _WARM_MARKERS)
    except OSError:
        return False


def prune_compiled_cache() -> None:
    """Remove other source versions' numba caches when this version's is new (`twolink.experiment.caches`).

    Every run calls it before its first compile; where this version's cache directory
    exists (every run but the first after an edit or an upgrade) it costs one ``stat``.
    """
    from ..model.jit import cache_dir
    from .caches import prune_numba_cache

    prune_numba_cache(cache_dir())


def warm_before_workers(workers: int) -> None:
    """Compile (once, here) the code ``workers`` (> 1) worker processes will load, when the cache is cold.

    Never fails the run it precedes: should compiling fail here, the workers compile (and
    report) it themselves.
    """
    if workers <= 1:
        return
    from ..model.jit import cache_dir

    prune_compiled_cache()
    if compiled_cache_is_warm(cache_dir()):
        return
    from ..control.laws import warm_up

    _log.debug("compiling the numba kernels once before %d workers start", workers)
    try:
        warm_up()
    except Exception as err:  # noqa: BLE001 - the workers will compile and report it themselves
        _log.debug("warm-up before the workers failed: %s: %s", type(err).__name__, err)
