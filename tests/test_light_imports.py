"""``twolink validate``, ``show`` and ``--help`` import neither the heavy output libraries nor
the simulator, numba or scipy (issue 9, item 4): checked in a fresh interpreter through
``sys.modules``. validate and show build what a run would build with the kernels interpreted
(`twolink.model.jit.interpreted`), so numba is not loaded for them. This is about which
modules load, not about time (`benchmarks/run.py` times the commands)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("matplotlib", "pyarrow", "pandas", "rerun", "numba", "llvmlite", "scipy", "twolink.sim.hybrid",
         "twolink.sim.compiled", "twolink.outputs.figures", "twolink.outputs.recording", "twolink.outputs.dataset")
PROBE = """\
import sys
{call}
heavy = {heavy!r}
print("LOADED", *sorted(set(m if m in heavy else m.split(".")[0] for m in sys.modules
                           if m in heavy or m.split(".")[0] in heavy)))
"""
CLI = """\
from twolink.cli import main
try:
    main({args!r})
except SystemExit as stop:
    assert stop.code in (0, None), stop.code
"""


def _loaded(call: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", PROBE.format(call=call, heavy=HEAVY)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()[-1].split()[1:]


@pytest.mark.parametrize("args", [
    ["--help"],
    ["validate", "experiments/"],
    ["show", "experiments/hop.yaml", "robot.m1=3"],
    ["show", "experiments/hop-amplitudes.yaml"],
    ["show", "experiments/drop.yaml"],  # its start is checked against the ground with the kinematics kernel
    ["run", "--help"],
    ["batch", "--help"],
])
def test_light_commands_load_no_heavy_module(args: list[str]) -> None:
    loaded = _loaded(CLI.format(args=args))
    assert loaded == [], f"twolink {' '.join(args)} loaded {loaded}"


def test_api_load_spec_loads_no_heavy_module() -> None:
    call = "import twolink\nfor name in ('drop', 'hop', 'gait', 'forces'):\n    twolink.load_spec(f'experiments/{name}.yaml')"
    assert _loaded(call) == []


def test_a_compiled_hop_loads_only_the_scipy_numba_needs() -> None:
    """Simulating the hop on the compiled method (build, plan, simulate) needs neither
    scipy.integrate nor scipy.optimize (~0.4 s of every run): the Dormand-Prince tableau is
    written out, the planner has its own brentq, psi_g's check is a trapezoidal rule. numba
    itself loads scipy.linalg (its LAPACK bindings)."""
    call = ("import sys\nimport twolink\nr = twolink.run(twolink.load_spec('experiments/hop.yaml'))\n"
            "assert r.outcome == 'hopped', r.outcome\n"
            "print('LOADED', *sorted(m for m in sys.modules if m.startswith(('scipy.integrate', 'scipy.optimize', "
            "'scipy.special', 'scipy.interpolate'))))")
    out = subprocess.run([sys.executable, "-c", call], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1].split()[1:] == []
