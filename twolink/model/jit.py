"""The one decorator that compiles the closed-form model functions (numba, cached on disk).

The model's equations are written once, as plain Python on floats and small arrays, and
compiled with ``numba.njit(cache=True)``: the same function is called from Python (through
a thin wrapper that takes `RobotParameters`) and from the compiled integrator in
`twolink.sim.compiled`. The first call of each function in a fresh install compiles it
(seconds); later processes load the machine code from ``__pycache__``.
"""

from __future__ import annotations

from numba import njit

__all__ = ["jit"]


def jit(*args, **kwargs):
    """``numba.njit`` with ``cache=True`` (and the same optional signature arguments)."""
    kwargs.setdefault("cache", True)
    return njit(*args, **kwargs)
