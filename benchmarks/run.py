"""twolink's speed, in one run: the issue-9 table, speed per contact mode, and MuJoCo beside it.

Run: ``python benchmarks/run.py [--repeat N] [--quick]`` (MuJoCo rows need the ``bench`` extra).
A benchmark, not a test: the numbers depend on the machine and its load; medians are printed.

1. The table of issue 9: ``hop.yaml`` build + simulate without outputs; a sweep of the
   hop-amplitudes points computing metrics only (build, simulate, metrics) on 2 warm worker
   processes; the CLI commands, each a fresh process; the README's main command
   (``twolink run experiments/hop.yaml``) as right after a fresh install (`fresh_install_run`):
   empty numba, matplotlib and point caches, twolink's sources without bytecode, JIT compile
   included, and how much of it numba spends compiling.
2. Simulated seconds per wall second in stance, slide and flight (`speed.py`'s cases).
3. The same work in MuJoCo (`mujoco_model.py`): a passive flight and the regulated pinned
   stance of `speed.py`'s stance case, twolink at its default tolerances and MuJoCo at 1 ms
   Euler and 0.5 ms RK4 with a Python control loop (the stance torque once per step, and per
   RK4 stage through ``mjcb_control``). Each with its wall time and its largest angle error
   against a twolink run at rtol = atol = 1e-12 (DOP853), and twolink's wall time over
   MuJoCo's for the same simulated time.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from speed import cases  # noqa: E402

from twolink.control.base import ZeroTorque  # noqa: E402
from twolink.model.state import Mode, make_state  # noqa: E402
from twolink.sim.hybrid import SimulationOptions, simulate  # noqa: E402

HOP = ROOT / "experiments" / "hop.yaml"
SWEEP = ROOT / "experiments" / "hop-amplitudes.yaml"
#: The reference: twolink's simulator at tight tolerances.
TIGHT = dict(rtol=1e-12, atol=1e-12, method="DOP853")
#: Samples compared with the reference [Hz].
SAMPLE_RATE = 200.0


def median_time(fn, repeat: int) -> tuple[float, object]:
    """(median wall time [s] of ``repeat`` calls after one warm-up call, the last result)."""
    out = fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


# --- 1. the table --------------------------------------------------------------------------

def _hop_once():
    from twolink.experiment.build import build
    from twolink.experiment.loader import load_spec

    setup = build(load_spec(HOP))
    return simulate(setup.params, setup.controller, setup.initial_state, setup.options)


def _sweep_point(spec) -> str:
    """One sweep point, metrics only (runs in a worker process)."""
    from twolink.experiment.build import build
    from twolink.experiment.metrics import simulate_metrics

    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    return simulate_metrics(spec, setup, traj)[1]


def _warm_worker(points: list) -> None:
    """Run every point once in a new worker: imports, and the compiled code of every path the
    sweep takes (kernels load on first use, so one point would leave a hop's plan and tracker cold)."""
    for spec in points:
        _sweep_point(spec)


def sweep_throughput(workers: int, rounds: int) -> float:
    """Points per second of the hop-amplitudes sweep, metrics only, on warm spawned workers."""
    from twolink.experiment.kinds.sweep import sweep_points
    from twolink.experiment.loader import load_spec

    one_round = sweep_points(load_spec(SWEEP), str(SWEEP))
    points = one_round * rounds
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_warm_worker,
                             initargs=(one_round,)) as pool:
        list(pool.map(_sweep_point, points[:workers]))  # every worker started (and warmed) before timing
        t0 = time.perf_counter()
        list(pool.map(_sweep_point, points))
        return len(points) / (time.perf_counter() - t0)


def cli_time(args: list[str], repeat: int) -> float:
    """Median wall time [s] of ``twolink ARGS`` in a fresh process (after one warm-up run)."""
    exe = Path(sys.executable).with_name("twolink")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-c", "from twolink.cli import console; console()"]
    return median_time(lambda: subprocess.run(cmd + args, check=True, capture_output=True, cwd=ROOT), repeat)[0]


#: The console script ``twolink`` (``twolink.cli:console``), with numba's compile events summed and
#: written to the file named by argv[1] (outermost compiles only: a callee compiles inside its caller).
_FRESH_MAIN = """
import json, os, sys, time
from twolink.cli import console, single_threaded_blas
single_threaded_blas(os.environ)  # as the console script does, before numba imports numpy
from numba.core import event

compiling = [0, 0.0, 0.0]  # depth, start of the outermost compile, total [s of this process's CPU time]


class Compiles(event.Listener):
    def on_start(self, ev):
        if compiling[0] == 0:
            compiling[1] = time.process_time()
        compiling[0] += 1

    def on_end(self, ev):
        compiling[0] -= 1
        if compiling[0] == 0:
            compiling[2] += time.process_time() - compiling[1]


event.register("numba:compile", Compiles())
report, sys.argv = sys.argv[1], ["twolink", *sys.argv[2:]]
try:
    code = console()
finally:
    with open(report, "w") as f:
        json.dump({"compile": compiling[2], "package": getattr(sys.modules.get("twolink"), "__file__", "")}, f)
sys.exit(code)
"""


def fresh_install_run(spec: Path = HOP) -> tuple[float, float, float]:
    """(wall time [s], CPU time [s], numba's compile CPU time [s]) of ``twolink run SPEC`` as right after a fresh install.

    A fresh process with empty caches in a temporary directory: ``NUMBA_CACHE_DIR`` (twolink's
    compiled kernels, `twolink.model.jit.cache_dir`), ``XDG_CACHE_HOME`` (the map point cache
    and, with ``MPLCONFIGDIR``, matplotlib's font cache), and a copy of the ``twolink`` package
    without ``__pycache__`` first on ``PYTHONPATH`` with ``PYTHONDONTWRITEBYTECODE``, so its
    modules compile from source (pip byte-compiles an installed package, so this is slightly
    pessimistic; the third-party packages keep the bytecode their install wrote). The output
    goes to the temporary directory. The compile time is the CPU time of numba's outermost
    ``numba:compile`` events in that process (type inference, lowering, LLVM; not cache writes).
    CPU times (the process's user + system) are the steadier numbers on a loaded machine.
    """
    with tempfile.TemporaryDirectory(prefix="twolink-fresh-") as tmp:
        tmp = Path(tmp)
        src = tmp / "src"
        shutil.copytree(ROOT / "twolink", src / "twolink", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPYCACHEPREFIX", "NUMBA_DISABLE_JIT")}
        env.update(
            NUMBA_CACHE_DIR=str(tmp / "numba"), XDG_CACHE_HOME=str(tmp / "cache"), MPLCONFIGDIR=str(tmp / "mpl"),
            PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=os.pathsep.join([str(src), env.get("PYTHONPATH", "")]).rstrip(os.pathsep),
        )
        report = tmp / "compile.json"
        cmd = [sys.executable, "-c", _FRESH_MAIN, str(report), "run", str(spec), "--out", str(tmp / "out")]
        t0, cpu0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True)
        wall, cpu1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise RuntimeError(f"fresh-install run failed ({done.returncode}): {done.stderr.strip()[-500:]}")
        measured = json.loads(report.read_text())
        if not Path(measured["package"]).is_relative_to(src):
            raise RuntimeError(f"the fresh-install run imported {measured['package']}, not the copy in {src}")
        cpu = cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime
        return wall, cpu, measured["compile"]


def table(repeat: int, quick: bool) -> None:
    hop, traj = median_time(_hop_once, repeat)
    rows = [("hop.yaml: build + simulate, no outputs", f"{hop * 1e3:8.1f} ms", "<= 30 ms", traj.outcome)]
    rate = sweep_throughput(2, 1 if quick else 2)
    rows.append(("hop sweep, metrics only, 2 workers (library)", f"{rate:8.1f} pt/s", ">= 30 pt/s", ""))
    with tempfile.TemporaryDirectory() as out:
        t = cli_time(["run", str(HOP), "--out", out, "-q"], 1 if quick else max(1, repeat // 2))
    rows.append(("twolink run experiments/hop.yaml, all outputs", f"{t:8.2f} s ", "<= 1.5 s", ""))
    rows.append(("twolink validate experiments/hop.yaml", f"{cli_time(['validate', str(HOP)], repeat):8.2f} s ",
                 "<= 0.3 s", ""))
    rows.append(("twolink --help", f"{cli_time(['--help'], repeat):8.2f} s ", "<= 0.3 s", ""))
    fresh = [fresh_install_run() for _ in range(1 if quick else 3)]
    wall, cpu, jit = (statistics.median(run[i] for run in fresh) for i in range(3))
    rows.append(("README command after a fresh install", f"{wall:8.2f} s ", "<= 15 s",
                 f"{cpu:.1f} s CPU, {jit:.1f} s of it numba compiling"))
    print("## The issue-9 table (medians)")
    print(f"{'what':48s} {'now':>12s} {'target':>11s}")
    for what, now, target, note in rows:
        print(f"{what:48s} {now:>12s} {target:>11s}  {note}")


# --- 2. speed per mode ---------------------------------------------------------------------

def per_mode(repeat: int) -> None:
    print("\n## Simulated seconds per wall second, spec default tolerances")
    print(f"{'case':8s} {'sim s / wall s':>15s} {'share in mode':>14s}")
    for name, mode, (p, ctrl, state, options) in cases():
        wall, traj = median_time(lambda: simulate(p, ctrl, state, options), repeat)
        simulated = traj.t[-1] - traj.t[0]
        print(f"{name:8s} {simulated / wall:15.2f} {traj.time_in_mode(mode) / simulated:14.0%}   ({traj.outcome})")


# --- 3. beside MuJoCo ----------------------------------------------------------------------

def _grid_rows(traj, t_final: float) -> np.ndarray:
    """The trajectory's angles (theta1, theta2) on the SAMPLE_RATE grid (event rows dropped)."""
    n = int(round(t_final * SAMPLE_RATE)) + 1
    grid = np.linspace(0.0, t_final, n)
    idx = np.searchsorted(traj.t, grid)
    idx = np.minimum(idx, len(traj.t) - 1)
    assert np.allclose(traj.t[idx], grid, atol=1e-12), "trajectory misses grid samples"
    return traj.state[idx][:, 2:4]


def _mujoco_run(model, data, start: np.ndarray, t_final: float, controller, per_stage: bool):
    """(wall time [s], angles on the SAMPLE_RATE grid) of a MuJoCo run with a Python control loop."""
    import mujoco
    import mujoco_model as mm

    dt = model.opt.timestep
    every = int(round(1.0 / (SAMPLE_RATE * dt)))
    steps = int(round(t_final / dt))
    mm.set_state(model, data, start)
    data.time = 0.0
    pinned = model.nq == 2
    out = np.empty((steps // every + 1, 2))
    out[0] = data.qpos[-2:]
    state = np.zeros(8)

    def torque(m, d) -> None:  # the controller at the current (stage) state
        if pinned:
            state[2:4], state[6:8] = d.qpos, d.qvel
        else:
            state[0:4], state[4:8] = d.qpos, d.qvel
        d.ctrl[0] = controller(d.time, state, Mode.STANCE if pinned else Mode.FLIGHT)

    if per_stage:
        mujoco.set_mjcb_control(torque)
    try:
        t0 = time.perf_counter()
        for k in range(1, steps + 1):
            if not per_stage:
                torque(model, data)
            mujoco.mj_step(model, data)
            if k % every == 0:
                out[k // every] = data.qpos[-2:]
        wall = time.perf_counter() - t0
    finally:
        mujoco.set_mjcb_control(None)
    return wall, out


def beside_mujoco(repeat: int) -> None:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        print("\n## MuJoCo: not installed (pip install -e '.[bench]')")
        return
    import mujoco_model as mm

    stance = next(c for c in cases() if c[0] == "stance")[2]
    p_flight = stance[0]
    flight_start = make_state(y=20.0, theta1=0.8, theta2=1.0, dtheta1=3.0, dtheta2=-2.0)
    work = [  # (name, params, controller, start, t_final, pinned)
        ("passive flight", p_flight, ZeroTorque(), flight_start, 1.9, False),
        ("regulated stance", stance[0], stance[1], stance[2], stance[3].t_final, True),
    ]
    print("\n## Beside MuJoCo: the same work, angles compared every 5 ms with twolink at rtol = atol = 1e-12")
    print(f"{'work':17s} {'engine':34s} {'sim s':>6s} {'wall ms':>9s} {'us/sim ms':>10s} {'max err rad':>12s}"
          f" {'twolink/this':>13s}")
    for name, p, ctrl, start, t_final, pinned in work:
        ref = simulate(p, ctrl, start, SimulationOptions(t_final=t_final, sample_rate=SAMPLE_RATE, **TIGHT))
        mode = Mode.STANCE if pinned else Mode.FLIGHT
        assert ref.time_in_mode(mode) == ref.t[-1] - ref.t[0], f"{name}: the reference leaves {mode.value}"
        expected = _grid_rows(ref, t_final)
        options = SimulationOptions(t_final=t_final, rtol=1e-9, atol=1e-10, max_step=0.01, sample_rate=SAMPLE_RATE)
        tl_wall, tl = median_time(lambda: simulate(p, ctrl, start, options), repeat)
        rows = [("twolink (RK45, rtol 1e-9, events)", tl_wall, np.abs(_grid_rows(tl, t_final) - expected).max())]
        engines = [("Euler", 1e-3, False), ("RK4", 5e-4, False)] + ([("RK4", 5e-4, True)] if pinned else [])
        for integrator, dt, per_stage in engines:
            model, data = mm.load(p, pinned=pinned, integrator=integrator, timestep=dt)
            walls, got = [], None
            for _ in range(repeat):
                w, got = _mujoco_run(model, data, start, t_final, ctrl, per_stage)
                walls.append(w)
            label = f"MuJoCo {integrator} {dt * 1e3:g} ms" + (", u per stage" if per_stage else
                                                             (", u per step" if pinned else ""))
            rows.append((label, statistics.median(walls), np.abs(got - expected).max()))
        for label, wall, err in rows:
            ratio = "" if label.startswith("twolink") else f"{tl_wall / wall:13.1f}"
            print(f"{name:17s} {label:34s} {t_final:6.2f} {wall * 1e3:9.2f} {wall / t_final * 1e3:10.1f}"
                  f" {err:12.2e} {ratio}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per row (the median is printed)")
    parser.add_argument("--quick", action="store_true", help="fewer CLI and sweep runs")
    args = parser.parse_args()
    print(f"twolink benchmarks, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}\n")
    table(args.repeat, args.quick)
    per_mode(args.repeat)
    beside_mujoco(args.repeat)


if __name__ == "__main__":
    main()
