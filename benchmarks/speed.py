"""Simulated seconds per wall-clock second in each contact mode, at the spec's default tolerances.

Run: ``python benchmarks/speed.py [--repeat N]`` (also part of ``benchmarks/run.py``).
A benchmark, not a test: numbers depend on the machine. Each case is dominated by one mode; the share of simulated time spent in that
mode is printed next to the speed.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from twolink.control.base import ZeroTorque
from twolink.control.stance import StanceRegulator, design_regulator
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode, make_state
from twolink.sim.hybrid import SimulationOptions, simulate

PHI = math.pi - 0.5
DEFAULTS = dict(rtol=1e-9, atol=1e-10, max_step=0.01, sample_rate=200.0)


def regulator_case(p: RobotParameters, amplitude: float, t_final: float):
    eq = equilibrium(p, PHI)
    orbit = make_orbit(p, PHI, amplitude)
    ctrl = StanceRegulator(p, design_regulator(p, eq, [-5.0] * 4), orbit)
    return p, ctrl, orbit.full_state(0.0), SimulationOptions(t_final=t_final, **DEFAULTS)


def cases():
    paper = RobotParameters()
    slippery = RobotParameters(mu_s=0.02, mu_d=0.02)
    yield "stance", Mode.STANCE, regulator_case(paper, 0.1, 5.0)
    yield "slide", Mode.SLIDE, regulator_case(slippery, 0.15, 5.0)
    yield "flight", Mode.FLIGHT, (
        paper, ZeroTorque(), make_state(y=20.0, theta1=0.8, theta2=1.0, dtheta1=3.0, dtheta2=-2.0),
        SimulationOptions(t_final=1.9, **DEFAULTS),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="runs per case; the best is reported")
    args = parser.parse_args()
    print(f"{'case':8s} {'sim s / wall s':>15s} {'share in mode':>14s} {'rows':>6s}")
    for name, mode, (p, ctrl, state, options) in cases():
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            traj = simulate(p, ctrl, state, options)
            best = min(best, time.perf_counter() - t0)
        simulated = traj.t[-1] - traj.t[0]
        share = traj.time_in_mode(mode) / simulated
        print(f"{name:8s} {simulated / best:15.2f} {share:14.0%} {len(traj):6d}   ({traj.outcome})")


if __name__ == "__main__":
    main()
