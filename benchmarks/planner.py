"""The flight planner's time and effort with 1-4 bump coefficients at the hop.yaml take-off.

Run: ``python benchmarks/planner.py [--repeat N]``. A benchmark, not a test: medians of the wall
time of `plan_flight` at the take-off state (and the take-off acceleration the hop controller
matches) of ``experiments/hop.yaml``, found by simulating it up to its first take-off.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import twolink.control.hop as hop
from twolink.control.flight import plan_flight
from twolink.experiment.build import build
from twolink.experiment.loader import load_spec
from twolink.sim.controller import ControllerFailure
from twolink.sim.hybrid import simulate

HOP = Path(__file__).resolve().parents[1] / "experiments" / "hop.yaml"


def first_takeoff() -> tuple[tuple, dict]:
    """plan_flight's arguments at hop.yaml's first take-off (the simulation is stopped there)."""
    setup = build(load_spec(HOP))
    seen = []

    def record(*args, **kwargs):
        seen.append((args, kwargs))
        raise ControllerFailure("no_drift_cancellation", "stopped at take-off by the benchmark", "benchmark")

    real, hop.plan_flight = hop.plan_flight, record
    try:
        simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    finally:
        hop.plan_flight = real
    return seen[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    repeat = parser.parse_args().repeat
    (p, t, state, n_max, _, min_clearance, acc0), kwargs = first_takeoff()
    print(f"{'coefficients':>12} {'median [s]':>11} {'effort [rad^2/s^3]':>19}  c")
    for k in (1, 2, 3, 4):
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            plan = plan_flight(p, t, state, n_max, k, min_clearance, acc0, **kwargs)
            times.append(time.perf_counter() - t0)
        print(f"{k:>12} {statistics.median(times):>11.3f} {plan.effort:>19.1f}  "
              + ", ".join(f"{c:.1f}" for c in plan.coefficients))


if __name__ == "__main__":
    main()
