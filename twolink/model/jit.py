"""The one decorator that compiles the closed-form model functions (numba, cached on disk).

The model's equations are written once, as plain Python on floats and small arrays, and
compiled with ``numba.njit(cache=True)``: the same function is called from Python (through
a thin wrapper that takes `RobotParameters`) and from the compiled integrator in
`twolink.sim.compiled`. The first call of each function in a fresh install compiles it
(seconds); later processes load the machine code from the cache.

numba checks a cached function against its own source file only, not against the files of
the functions it calls (the integrator inlines the model's kernels). The cache therefore
lives in a directory named by a hash of the sources of ``twolink/model``, ``twolink/sim``
and ``twolink/control``: ``$NUMBA_CACHE_DIR`` or ``$XDG_CACHE_HOME`` (default ``~/.cache``),
then ``twolink-numba/<hash>``. Editing any of them starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import inspect
import os
from functools import lru_cache
from pathlib import Path

import numba
from numba import njit

__all__ = ["jit", "cache_dir"]

_PACKAGE = Path(__file__).resolve().parent.parent
_COMPILED_PACKAGES = ("model", "sim", "control")


@lru_cache(maxsize=None)
def cache_dir() -> str:
    """Directory of twolink's numba cache for the present sources."""
    digest = hashlib.sha256(numba.__version__.encode())
    for sub in _COMPILED_PACKAGES:
        for path in sorted((_PACKAGE / sub).glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "twolink-numba"
    )
    return os.path.join(base, digest.hexdigest()[:16])


def jit(*args, **kwargs):
    """``numba.njit(cache=True)`` (with the same optional signature), cached in `cache_dir`."""
    kwargs.setdefault("cache", True)

    def decorate(fn):
        previous = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = cache_dir()  # read when the dispatcher picks its cache locator
        try:
            return njit(*args, **kwargs)(fn)
        finally:
            numba.config.CACHE_DIR = previous

    if len(args) == 1 and inspect.isfunction(args[0]):
        fn, args = args[0], ()
        return decorate(fn)
    return decorate
