"""``twolink validate``, ``show`` and ``--help`` import neither the heavy output libraries nor
the simulator (issue 9, item 4): checked in a fresh interpreter through ``sys.modules``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = """\
import sys
from twolink.cli import main
try:
    main({args!r})
except SystemExit as stop:
    assert stop.code in (0, None), stop.code
heavy = ("matplotlib", "pyarrow", "rerun", "twolink.sim.hybrid", "twolink.outputs.figures",
         "twolink.outputs.recording", "twolink.outputs.dataset")
print("LOADED", *sorted(m for m in sys.modules if m in heavy or m.split(".")[0] in heavy))
"""


@pytest.mark.parametrize("args", [
    ["--help"],
    ["validate", "experiments/"],
    ["show", "experiments/hop.yaml", "robot.m1=3"],
    ["show", "experiments/hop-amplitudes.yaml"],
    ["run", "--help"],
    ["batch", "--help"],
])
def test_light_commands_do_not_load_outputs_or_the_simulator(args: list[str]) -> None:
    out = subprocess.run([sys.executable, "-c", PROBE.format(args=args)], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = out.stdout.strip().splitlines()[-1].split()
    assert loaded == ["LOADED"], f"twolink {' '.join(args)} loaded {loaded[1:]}"


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"]])
def test_help_does_not_load_the_compiled_kernels_or_scipy(args: list[str]) -> None:
    probe = PROBE.replace('heavy = (', 'heavy = ("numba", "scipy", ')
    out = subprocess.run([sys.executable, "-c", probe.format(args=args)], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1].split() == ["LOADED"]
