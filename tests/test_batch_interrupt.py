"""An interrupted parallel batch stops its workers and leaves no half-written output."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SWEEP = """\
name: {name}
kind: sweep
initial: {{equilibrium: true}}
controller: {{type: regulator, orbit: {{amplitude: 0.15}}}}
simulation: {{t_final: 3.0, method: RK45}}  # the scipy reference: slow enough to be interrupted mid-run
sweep: {{parameter: robot.m1, values: [1.5, 2.0, 2.5, 3.0, 3.5, 4.0]}}
outputs: {{recording: false}}
"""


@pytest.mark.skipif(os.name != "posix", reason="process groups and SIGTERM")
def test_sigterm_stops_a_parallel_batch_cleanly(tmp_path: Path) -> None:
    specs = tmp_path / "specs"
    specs.mkdir()
    for name in ("a", "b", "c"):
        (specs / f"{name}.yaml").write_text(SWEEP.format(name=name))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "twolink.cli", "batch", str(specs), "--jobs", "2", "--out-root", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while not any(out.glob("*.tmp-*")) and time.monotonic() < deadline:  # wait until runs are under way
        time.sleep(0.05)
    assert any(out.glob("*.tmp-*")), "no run started"
    os.killpg(proc.pid, signal.SIGTERM)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    time.sleep(1.0)  # a worker that kept running would write after this point
    leftovers = sorted(p.name for p in out.iterdir() if ".tmp-" in p.name or ".old-" in p.name)
    assert leftovers == []
    assert len([p for p in out.iterdir() if (p / "summary.json").exists()]) < 3  # not everything ran
