"""Speed of the simulator: hop.yaml build + simulate, the planner's share apart, per integrator.

Run: ``python benchmarks/sim_speed.py [--repeat N]``. A benchmark, not a test: numbers
depend on the machine (and on what else runs on it: wall and CPU time are both printed).
The first, untimed run of each method loads or compiles the numba code.

Printed per method (``compiled``, the default, and ``RK45``, the scipy reference):
medians of build + simulate, of the flight planner inside it (`plan_flight`, called at
take-off), of the simulation without the planner, and simulated seconds per wall second
in stance, slide and flight (the cases of ``benchmarks/speed.py``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

import twolink.control.hop as hop_module  # noqa: E402
from twolink.experiment.build import build  # noqa: E402
from twolink.experiment.loader import load_spec  # noqa: E402
from twolink.sim.hybrid import simulate  # noqa: E402

from speed import cases  # noqa: E402


class _PlannerClock:
    """Wraps `plan_flight` as the hop controller calls it, summing its wall and CPU time."""

    def __init__(self) -> None:
        self.original = hop_module.plan_flight
        self.wall = self.cpu = 0.0
        hop_module.plan_flight = self

    def __call__(self, *args, **kwargs):
        w, c = time.perf_counter(), time.process_time()
        try:
            return self.original(*args, **kwargs)
        finally:
            self.wall += time.perf_counter() - w
            self.cpu += time.process_time() - c


def hop_times(method: str, repeat: int, clock: _PlannerClock) -> dict[str, float]:
    spec = load_spec(ROOT / "experiments" / "hop.yaml")
    rows = []
    for i in range(repeat + 1):
        clock.wall = clock.cpu = 0.0
        w, c = time.perf_counter(), time.process_time()
        s = build(spec)
        traj = simulate(s.params, s.controller, s.initial_state, replace(s.options, method=method))
        wall, cpu = time.perf_counter() - w, time.process_time() - c
        assert traj.outcome == "completed", traj.message
        if i:  # the first run loads the compiled code
            rows.append((wall, cpu, clock.wall, clock.cpu))
    med = [statistics.median(r[k] for r in rows) for k in range(4)]
    return {"wall": med[0], "cpu": med[1], "planner_wall": med[2], "planner_cpu": med[3],
            "sim_wall": statistics.median(r[0] - r[2] for r in rows),
            "sim_cpu": statistics.median(r[1] - r[3] for r in rows)}


def mode_speeds(method: str, repeat: int) -> dict[str, float]:
    out = {}
    for name, _, (p, ctrl, state, options) in cases():
        options = replace(options, method=method)
        simulate(p, ctrl, state, options)
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            traj = simulate(p, ctrl, state, options)
            best = min(best, time.perf_counter() - t0)
        out[name] = (traj.t[-1] - traj.t[0]) / best
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per case (medians / best)")
    args = parser.parse_args()
    clock = _PlannerClock()
    print("hop.yaml, build + simulate, no outputs [ms]       wall (cpu)")
    speeds = {}
    for method in ("compiled", "RK45"):
        h = hop_times(method, args.repeat, clock)
        print(f"  {method:8s} total {1e3 * h['wall']:8.1f} ({1e3 * h['cpu']:7.1f})   planner "
              f"{1e3 * h['planner_wall']:7.1f} ({1e3 * h['planner_cpu']:7.1f})   simulation without planner "
              f"{1e3 * h['sim_wall']:7.1f} ({1e3 * h['sim_cpu']:6.1f})")
        speeds[method] = mode_speeds(method, args.repeat)
    print("simulated s per wall s      " + "  ".join(f"{n:>9s}" for n in speeds["compiled"]))
    for method, sp in speeds.items():
        print(f"  {method:24s} " + "  ".join(f"{v:9.1f}" for v in sp.values()))


if __name__ == "__main__":
    main()
