"""The lazy kernels of `twolink.model.jit`: compiled and interpreted give the same values, and
compilation waits for the first call.

Every kernel of ``twolink/model`` and ``twolink/control`` (enumerated through
`twolink.model.jit.kernels`, not listed here) is called on random inputs twice: compiled, and
under `interpreted` (its Python function, with the kernels it calls interpreted too). A new
kernel whose argument names this file does not know fails `test_every_kernel_has_inputs`.
"""

from __future__ import annotations

import importlib
import inspect
import math
import pickle
import pkgutil
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from twolink.model.jit import Kernel, interpreted, kernels
from twolink.model.parameters import RobotParameters
from twolink.model.state import MODE_CODE

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("model", "control")
TOL = 1e-12
SAMPLES = 8
PHI = math.pi - 0.5


def _import_all() -> None:
    for sub in PACKAGES:
        package = importlib.import_module(f"twolink.{sub}")
        for info in pkgutil.iter_modules(package.__path__):
            importlib.import_module(f"twolink.{sub}.{info.name}")


def _model_kernels() -> list[Kernel]:
    _import_all()
    return [k for k in kernels() if k.__module__.split(".")[1] in PACKAGES]


def _params(rng: np.random.Generator) -> RobotParameters:
    return RobotParameters(m1=rng.uniform(0.5, 4), m2=rng.uniform(2, 10), m3=rng.uniform(2, 10),
                           l1=rng.uniform(0.3, 1), l2=rng.uniform(0.3, 1.2), g=9.8,
                           mu_s=rng.uniform(0.3, 1), mu_d=rng.uniform(0.1, 0.3))


def _state(rng: np.random.Generator) -> np.ndarray:
    return np.r_[rng.uniform(-1, 1), rng.uniform(0, 0.5), rng.uniform(-math.pi, math.pi, 2),
                 rng.uniform(-2, 2, 2), rng.uniform(-4, 4, 2)]


def _law_parameters(rng: np.random.Generator, which: str) -> np.ndarray:
    """A law's parameter array as the controllers build it (`twolink.control.laws`)."""
    from twolink.control.laws import constant_law, regulator_law, tracker_law
    from twolink.control.zero_dynamics import equilibrium, make_orbit

    p = RobotParameters()
    k = rng.uniform(-50, 50, 4)
    if which == "tracker":
        return tracker_law(rng.uniform(5, 30), rng.uniform(20, 200), rng.choice([None, 40.0]), rng.uniform(0, 1),
                           rng.uniform(0.2, 0.6), rng.uniform(-3, 3, 6))[1]
    if which == "constant":
        return constant_law(rng.uniform(-5, 5))[1]
    target = rng.choice(["orbit", "equilibrium", "approach", "orbit_approach"])
    if target in ("orbit", "orbit_approach"):
        goal = make_orbit(p, PHI, rng.uniform(0.05, 0.6), rng.uniform(0, 2 * math.pi), allow_under_ground=True)
        if target == "orbit_approach":
            goal = ("orbit_approach", goal, [rng.uniform(0, 1), *rng.uniform(-1, 1, 4), rng.uniform(0.1, 1)])
    elif target == "equilibrium":
        goal = equilibrium(p, PHI)
    else:
        goal = ("approach", [*rng.uniform(-1, 1, 2), rng.uniform(0, 1), *rng.uniform(-1, 1, 4), rng.uniform(0.1, 1)])
    turns = 2 * math.pi * rng.integers(-1, 2, 2).astype(float)
    return regulator_law(k, rng.choice([None, 30.0]), 1e-3, rng.uniform(0, 1), goal, turns)[1]


#: Inputs by argument name: rng -> value (the kernel's name picks among layouts where it matters).
def _argument(kernel: Kernel, name: str, rng: np.random.Generator, pa: np.ndarray, state: np.ndarray):
    kname = kernel.__name__
    if name == "pa":
        return pa
    if name == "state":
        return state
    if name in ("M", "h"):
        from twolink.model.dynamics import mass_matrix_and_bias_kernel

        M, h = mass_matrix_and_bias_kernel.py_func(pa, state)
        return M if name == "M" else h
    if name == "lp":
        if kname == "_polyval":
            return rng.uniform(-2, 2, 12)
        if kname == "_tracker":
            return _law_parameters(rng, "tracker")
        if kname in ("_regulator", "_regulator_reference"):
            return _law_parameters(rng, "regulator")
        return _law_parameters(rng, str(rng.choice(["tracker", "constant", "regulator"])))
    if name == "out":
        return np.full(6, -7.0)
    if name == "mode":
        return int(rng.choice(list(MODE_CODE.values())))
    if name == "direction":
        return int(rng.choice([-1, 1]))
    if name == "start":
        return int(rng.integers(0, 6))
    if name == "n":
        return int(rng.integers(1, 7))
    if name == "m":  # elliptic parameter, its three branches included
        return float(rng.choice([0.0, 5e-10, 1.0, 0.99999999995, rng.uniform(0, 1), rng.uniform(0, 1)]))
    if name in ("l1", "l2"):
        return float(rng.uniform(0.3, 1.2))
    if name == "tau":  # a time constant [s]
        return float(rng.uniform(0.05, 1.0))
    if name == "r":  # a time since t0 [s], >= 0
        return float(rng.uniform(0.0, 2.0))
    if name in ("u", "t", "x", "y", "theta1", "theta2", "e0", "de0") or (len(name) == 1 and name in "abcdefghi") or name in (
            "r0", "r1", "r2"):
        return float(rng.uniform(-3, 3))
    raise KeyError(name)


def _flat(value) -> np.ndarray:
    if isinstance(value, tuple):
        return np.concatenate([_flat(v) for v in value]) if value else np.empty(0)
    return np.atleast_1d(np.asarray(value, dtype=float)).ravel()


def test_every_kernel_has_inputs():
    found = _model_kernels()
    names = {k.__name__ for k in found}
    assert {"mass_matrix_and_bias_kernel", "mode_dynamics_kernel", "ellipj", "_torque_law"} <= names
    rng = np.random.default_rng(0)
    pa, state = _params(rng).array, _state(rng)
    for kernel in found:
        for name in inspect.signature(kernel.py_func).parameters:
            try:
                _argument(kernel, name, rng, pa, state)
            except KeyError:
                pytest.fail(f"{kernel!r}: no random input for its argument {name!r}; add one to tests/test_jit.py")


@pytest.mark.parametrize("kernel", _model_kernels(), ids=lambda k: f"{k.__module__.split('.')[-1]}.{k.__name__}")
def test_interpreted_kernel_gives_the_compiled_value(kernel: Kernel):
    rng = np.random.default_rng(zlib.crc32(kernel.__qualname__.encode()))
    names = list(inspect.signature(kernel.py_func).parameters)
    for _ in range(SAMPLES):
        pa, state = _params(rng).array, _state(rng)
        args = [_argument(kernel, name, rng, pa, state) for name in names]
        fresh = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        compiled = kernel.dispatcher(*args)
        with interpreted():
            plain = kernel(*fresh)
        a, b = _flat(compiled), _flat(plain)
        assert a.shape == b.shape
        np.testing.assert_allclose(b, a, rtol=TOL, atol=TOL, equal_nan=True, err_msg=repr(kernel))
        for i, name in enumerate(names):  # arrays the kernel writes into (out) agree as well
            if isinstance(args[i], np.ndarray):
                np.testing.assert_allclose(fresh[i], args[i], rtol=TOL, atol=TOL, equal_nan=True,
                                           err_msg=f"{kernel!r}: {name}")


def test_interpreted_runs_python_and_is_undone_on_exit():
    from twolink.model.dynamics import mass_matrix_and_bias_kernel as kernel

    calls = []
    original = kernel.py_func
    kernel.py_func = lambda *a: calls.append(a) or original(*a)
    try:
        pa, state = RobotParameters().array, np.zeros(8)
        with pytest.raises(RuntimeError):
            with interpreted():
                kernel(pa, state)
                raise RuntimeError
        assert len(calls) == 1
        kernel(pa, state)  # compiled again outside the block
        assert len(calls) == 1
    finally:
        kernel.py_func = original


def test_module_keeps_the_kernel_after_a_caller_is_compiled():
    import twolink.model.contact as contact
    from twolink.model.dynamics import mass_matrix_and_bias_kernel

    contact.flight_joint_response_kernel(RobotParameters().array, np.zeros(8))
    assert isinstance(contact.mass_matrix_and_bias_kernel, Kernel)
    assert contact.mass_matrix_and_bias_kernel is mass_matrix_and_bias_kernel


def test_kernel_pickles_by_name():
    from twolink.control.elliptic import ellipj

    assert pickle.loads(pickle.dumps(ellipj)) is ellipj


def test_importing_the_model_and_controllers_does_not_import_numba():
    probe = ("import sys, twolink.model.contact, twolink.control.stance, twolink.control.hop, "
             "twolink.sim.controller; print(sorted(m for m in ('numba', 'llvmlite', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_law_signature_is_still_exported():
    from numba.core.typing.templates import Signature

    from twolink.sim import controller

    assert isinstance(controller.LAW_SIGNATURE, Signature)
    assert controller.LAW_SIGNATURE == controller.law_signature()
    with pytest.raises(AttributeError):
        controller.NO_SUCH_NAME  # noqa: B018


def test_kernel_exposes_its_dispatcher():
    from twolink.control.elliptic import ellipj

    ellipj(0.3, 0.5)
    assert ellipj.signatures and ellipj.signatures == ellipj.dispatcher.signatures
    with pytest.raises(AttributeError):
        ellipj._no_such_attribute  # noqa: B018
