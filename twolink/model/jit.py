"""The one decorator that compiles the closed-form model functions (numba, cached on disk).

The model's equations are written once, as plain Python on floats and small arrays, and
compiled with ``numba.njit(cache=True)``: the same function is called from Python (through
a thin wrapper that takes `RobotParameters`) and from the compiled integrator in
`twolink.sim.compiled`. The first call of each function in a fresh install compiles it
(seconds); later processes load the machine code from the cache.

Compilation is lazy: `jit` returns a `Kernel`, which keeps the Python function and builds
its numba dispatcher on its first call (or when a kernel that calls it is built), so that
importing the model imports neither numba nor its compiler. numba resolves a function's
globals when it compiles it, so a kernel is compiled as a copy of its function whose
globals (and closure cells) hold the dispatchers of the kernels it calls; the module keeps
the `Kernel` objects. The copy has the same code, name and source file, hence the same
on-disk cache entry as the function itself.

numba checks a cached function against its own source file only, not against the files of
the functions it calls (the integrator inlines the model's kernels). The cache therefore
lives in a directory named by a hash of the sources of ``twolink/model``, ``twolink/sim``
and ``twolink/control``: ``$NUMBA_CACHE_DIR`` or ``$XDG_CACHE_HOME`` (default ``~/.cache``),
then ``twolink-numba/<hash>``. Editing any of them starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import os
import threading
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from functools import lru_cache, update_wrapper
from pathlib import Path
from typing import Any

__all__ = ["Kernel", "jit", "cache_dir", "interpreted", "kernels"]

_PACKAGE = Path(__file__).resolve().parent.parent
_COMPILED_PACKAGES = ("model", "sim", "control")

#: Every kernel `jit` made, in the order their modules defined them (see `kernels`).
_KERNELS: list[Kernel] = []
_INTERPRETED: ContextVar[bool] = ContextVar("twolink_interpreted", default=False)
_BUILD_LOCK = threading.RLock()


@lru_cache(maxsize=None)
def cache_dir() -> str:
    """Directory of twolink's numba cache for the present sources (and numba's version).

    numba's version is read from its installed metadata, not by importing it, so that asking
    for the directory (e.g. to prune other versions' caches before a run forks) loads no numba.
    """
    from importlib.metadata import version

    digest = hashlib.sha256(version("numba").encode())
    for sub in _COMPILED_PACKAGES:
        for path in sorted((_PACKAGE / sub).glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "twolink-numba"
    )
    return os.path.join(base, digest.hexdigest()[:16])


class Kernel:
    """A function compiled by numba on first use; `py_func` is the same function uncompiled.

    Calling the kernel calls its numba dispatcher (`dispatcher`, built on first use), or,
    inside `interpreted`, ``py_func``. ``signature`` is numba's (compiled eagerly when the
    dispatcher is built) or a function returning it, called then. Other kernels call it by
    its global name (resolved when they are built); to hand it to compiled code as a value
    (a first-class function argument, like a control law), pass ``kernel.dispatcher``: numba
    cannot type the `Kernel` object itself. The dispatcher's other attributes (``signatures``,
    ``inspect_types``, ...) are reachable on the kernel.
    """

    def __init__(self, py_func: Callable, signatures: tuple = (), options: dict | None = None,
                 signature: Any = None) -> None:
        self.py_func = py_func
        self._signatures = signatures
        self._signature = signature
        self._options = dict(options or {})
        self._dispatcher: Any = None
        self._building = False
        update_wrapper(self, py_func)

    @property
    def dispatcher(self) -> Any:
        """The numba dispatcher (built, and with a signature compiled or loaded from the cache, on first use)."""
        if self._dispatcher is None:
            with _BUILD_LOCK:
                if self._dispatcher is None:
                    self._dispatcher = self._build()
        return self._dispatcher

    def __call__(self, *args: Any) -> Any:
        if _INTERPRETED.get():
            return self.py_func(*args)
        dispatcher = self._dispatcher
        if dispatcher is None:
            dispatcher = self.dispatcher
        return dispatcher(*args)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):  # no dispatcher (nor numba import) for protocol look-ups
            raise AttributeError(name)
        return getattr(self.dispatcher, name)

    def __reduce__(self) -> tuple:
        return _kernel_named, (self.__module__, self.__qualname__)

    def __repr__(self) -> str:
        return f"<twolink kernel {self.__module__}.{self.__qualname__}>"

    def _build(self) -> Any:
        if self._building:
            raise TypeError(f"{self!r} calls itself through other kernels; numba cannot build it lazily")
        self._building = True
        try:
            import numba

            target = _with_dispatchers(self.py_func)
            signatures = self._signatures
            if self._signature is not None:
                signature = self._signature() if callable(self._signature) else self._signature
                signatures = (signature,)
            previous = numba.config.CACHE_DIR
            numba.config.CACHE_DIR = cache_dir()  # read when the dispatcher picks its cache locator
            try:
                return numba.njit(*signatures, **self._options)(target)
            finally:
                numba.config.CACHE_DIR = previous
        finally:
            self._building = False


def _kernel_named(module: str, qualname: str) -> Kernel:
    """The kernel ``module.qualname`` (unpickling: a kernel is pickled by name, as a function is)."""
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _global_names(code: types.CodeType) -> set[str]:
    """Names a code object and the code objects nested in it may look up as globals."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _global_names(const)
    return names


def _with_dispatchers(fn: Callable) -> Callable:
    """``fn``, or a copy of it whose globals and closure cells hold dispatchers instead of kernels."""
    module_globals = fn.__globals__
    replaced = {
        name: module_globals[name].dispatcher
        for name in _global_names(fn.__code__)
        if isinstance(module_globals.get(name), Kernel)
    }
    closure = fn.__closure__
    if closure is not None and any(isinstance(cell.cell_contents, Kernel) for cell in closure):
        closure = tuple(
            types.CellType(cell.cell_contents.dispatcher) if isinstance(cell.cell_contents, Kernel) else cell
            for cell in closure
        )
    if not replaced and closure is fn.__closure__:
        return fn
    copy = types.FunctionType(fn.__code__, {**module_globals, **replaced}, fn.__name__, fn.__defaults__, closure)
    copy.__qualname__ = fn.__qualname__
    copy.__kwdefaults__ = fn.__kwdefaults__
    copy.__doc__ = fn.__doc__
    return copy


def jit(*args: Any, signature: Any = None, **kwargs: Any) -> Any:
    """``numba.njit(cache=True)`` (with the same optional signatures), lazily, cached in `cache_dir`.

    ``@jit`` or ``@jit(sig, ...)`` give a `Kernel`; ``signature=`` may be a function returning
    numba's signature, so that the decorating module need not import numba.
    """
    kwargs.setdefault("cache", True)

    def decorate(fn: Callable) -> Kernel:
        kernel = Kernel(fn, args, kwargs, signature)
        _KERNELS.append(kernel)
        return kernel

    if len(args) == 1 and inspect.isfunction(args[0]) and signature is None:
        fn, args = args[0], ()
        return decorate(fn)
    return decorate


def kernels() -> tuple[Kernel, ...]:
    """Every `Kernel` made so far (those of the modules imported so far), in definition order."""
    return tuple(_KERNELS)


@contextmanager
def interpreted() -> Iterator[None]:
    """Within this block every kernel runs its Python function (`Kernel.py_func`) instead of compiled code.

    For checks that need no speed (``twolink validate`` building what a run would build):
    they then import neither numba nor its cache. The functions are the same source, so
    the results agree with the compiled ones to rounding (`tests/test_jit.py`); runs use
    the compiled kernels.
    """
    token = _INTERPRETED.set(True)
    try:
        yield
    finally:
        _INTERPRETED.reset(token)
