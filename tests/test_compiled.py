"""The compiled hot path (`twolink.sim.compiled`, `twolink.control.laws`) against its references.

* Jacobi elliptic functions against scipy;
* each compiled torque law against its Python controller (torque and reference);
* the compiled simulation against the scipy reference (RK45) on every committed experiment:
  same outcome and events, event times to 1e-8 s, event and sample states to 1e-7 (a gait: to
  a tolerance per hop, see `gait_state_tolerance`);
* the reference driver against a direct `solve_ivp` call.

The two paths take the same RK45 steps but do not agree to rounding error: the compiled torque
laws are evaluated in another form (to ~1e-10 relative, `test_tracker_law_matches_python`), and
a located event or a step-size decision moved by that much changes what follows by the
integration error itself. Measured (max |state| difference of the samples): hop.yaml 4e-9
between the paths, while the reference against itself with only its step sequence changed
(the start's x moved by 1 m, which changes the error weights and nothing in the dynamics)
differs by 1.2e-7 within that one hop: the paths agree far better than the integration is
accurate.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import ellipj as scipy_ellipj

from twolink.control.base import ConstantTorque, ZeroTorque
from twolink.control.elliptic import ellipj
from twolink.control.stance import Approach, StanceRegulator, design_regulator
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.experiment.build import build
from twolink.experiment.kinds.sweep import sweep_points
from twolink.experiment.loader import load_spec
from twolink.model.contact import flight_dynamics
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode, make_state
from twolink.sim.compiled import LAW_OUT_SIZE
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
PHI = math.pi - 0.5
EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
EVENT_TIME_TOL = 1e-8  # [s]
STATE_TOL = 1e-7  # [m, rad, m/s, rad/s]
#: State tolerance at a touchdown [m, rad, m/s, rad/s]: the paths agree to ~4e-12 there. The planned landing,
#: where the tracker's torque jumps (theta2_d'' of the plan to the extension's 0), comes ~1e-10 s before the
#: touchdown; when the tracker branched on s = 1 inside a step, rounding of t chose the branch differently
#: in the two paths and the touchdown states differed by 3e-10 to 3e-8 (now a law change, `test_flight_end`).
TOUCHDOWN_STATE_TOL = 1e-10
#: State tolerance of a gait's first cycle and the factor per further hop [m, rad, m/s, rad/s].
GAIT_STATE_TOL = {"rest": (2e-6, 1.0), "continuous": (2e-6, 2.0)}


def test_the_compiled_tableau_is_scipys_rk45_bit_for_bit():
    """The compiled integrator writes the Dormand-Prince tableau out (so a run does not import
    scipy.integrate); it must be scipy's RK45's, double for double, or the two paths drift apart."""
    from scipy.integrate import RK45

    from twolink.sim import compiled

    for name in ("A", "B", "C", "E", "P"):
        ours, theirs = getattr(compiled, "_" + name), np.asarray(getattr(RK45, name), dtype=float)
        assert ours.shape == theirs.shape, name
        assert np.array_equal(ours, theirs), name
    assert compiled._N_STAGES == RK45.n_stages
    assert compiled._ESTIMATOR_ORDER_PLUS_1 == RK45.error_estimator_order + 1


def test_ellipj_matches_scipy():
    rng = np.random.default_rng(1)
    ms = np.r_[0.0, 1e-12, 1e-9, 2e-9, 0.01, 0.5, 0.99, 0.9999999999, 1.0, rng.uniform(0, 1, 60)]
    us = np.r_[0.0, 1e-3, -2.0, rng.uniform(-40, 40, 30)]
    worst = 0.0
    for m in ms:
        for u in us:
            worst = max(worst, float(np.max(np.abs(np.array(ellipj(u, m)) - np.array(scipy_ellipj(u, m))))))
    assert worst < 1e-12
    assert all(math.isnan(v) for v in ellipj(0.3, 1.5))


def _law_value(controller, mode, t, state):
    kernel, lp = controller.compiled_law(mode)
    out = np.empty(LAW_OUT_SIZE)
    u = kernel(P.array, lp, float(t), np.ascontiguousarray(state, dtype=float), out)
    return u, out


def _random_states(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    eq = equilibrium(P, PHI)
    out = []
    for _ in range(n):
        s = eq.state() + np.r_[0.0, 0.0, rng.normal(0, 0.3, 2), rng.normal(0, 1.0, 4)]
        s[3] += 2 * math.pi * rng.integers(-1, 2)  # angle wrapping of the error
        out.append(s)
    return out


@pytest.mark.parametrize("target", ["orbit", "equilibrium", "approach", "orbit_approach", "orbit_entry",
                                    "equilibrium_entry"])
def test_regulator_law_matches_python(target):
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = make_orbit(P, PHI, 0.4, 1.3)
    start = np.array([eq.theta1 + 0.2, eq.theta2 - 0.3, 0.5, -0.4])
    ref = {
        "orbit": orbit,
        "equilibrium": eq,
        "approach": Approach(eq, 0.7, start, 0.25),
        "orbit_approach": Approach(orbit, 0.7, start, 0.25, t_ref0=0.2),
        "orbit_entry": orbit,  # an Approach to the orbit from each state where it takes over (entry_time)
        "equilibrium_entry": eq,
    }[target]
    entry_time = 0.3 if target.endswith("_entry") else 0.0
    for limit in (None, 40.0):
        reg = StanceRegulator(P, design, ref, torque_limit=limit, t_ref0=0.2, entry_time=entry_time)
        for i, s in enumerate(_random_states(20, 3)):
            t = 0.37 * i
            reg.take_over(t - 0.1, s)  # the turns taken off the errors, fixed at each state's own branch
            u, out = _law_value(reg, Mode.STANCE, t, s)
            assert u == pytest.approx(reg(t, s, Mode.STANCE), rel=1e-12, abs=1e-9)
            np.testing.assert_allclose(out[:4], reg.reference(t, Mode.STANCE), rtol=0, atol=1e-12)
            assert out[5] == 0.0


def test_regulator_law_fails_where_python_raises():
    eq = equilibrium(P, PHI)
    reg = StanceRegulator(P, design_regulator(P, eq, [-5.0] * 4), eq, singular_tol=1e9)
    reg.take_over(0.0, eq.state())
    u, out = _law_value(reg, Mode.STANCE, 0.0, eq.state())
    assert out[5] != 0.0 and math.isnan(u) and out[4] < 0


def test_constant_laws():
    for c, value in ((ZeroTorque(), 0.0), (ConstantTorque(7.5), 7.5)):
        u, out = _law_value(c, Mode.FLIGHT, 0.3, make_state(y=1.0))
        assert u == value and np.isnan(out[:4]).all() and out[4] == np.inf


@pytest.fixture(scope="module")
def hop_runs():
    """hop.yaml on both paths, with the controllers (their flight plans) kept."""
    spec = load_spec(EXPERIMENTS / "hop.yaml")
    runs = {}
    for method in ("RK45", "compiled"):
        s = build(spec)
        runs[method] = (s, simulate(s.params, s.controller, s.initial_state, replace(s.options, method=method)))
    return runs


def test_tracker_law_matches_python(hop_runs):
    setup, _ = hop_runs["compiled"]
    hop = setup.controller
    assert hop.plans, "the hop took off"
    plan = hop.plans[0]
    hop._plan = plan  # the controller in its flight phase
    try:
        rng = np.random.default_rng(5)
        for s in _random_states(15, 7):
            t = plan.t_takeoff + plan.T * rng.uniform(-0.2, 1.2)  # also outside the plan
            u, out = _law_value(hop, Mode.FLIGHT, t, s)
            assert u == pytest.approx(hop(t, s, Mode.FLIGHT), rel=1e-10, abs=1e-8)
            np.testing.assert_allclose(out[:4], hop.reference(t, Mode.FLIGHT), rtol=1e-12, atol=1e-12)
    finally:
        hop._plan = None


def gait_state_tolerance(mode: str, landings, t: np.ndarray) -> np.ndarray:
    """The state tolerance at times t [s] of a gait: GAIT_STATE_TOL's first value in the first cycle, times
    its factor for every landing before t.

    Per hop the paths move apart by the integration error, magnified by the flight planner: the plan's
    bump coefficient moves ~130 times as much as the take-off's p_theta1 (gait.yaml: take-offs 7e-9 apart
    give plans 1.4e-6 apart and flights 7e-7 apart, while the take-off and landing states agree to 3e-8).
    The reference against itself with its step sequence changed (x0 + 1 m) differs as much, up to 4.3e-7
    per cycle: integration error, not a discrepancy of the paths (the rests, on the reference integrator in
    both, and the rejoined orbit, compiled, included). The rest gait does not accumulate deviations (its
    return map contracts, spectral radius 0.1), so 2e-6 in every cycle; along the continuous gait they grow
    from hop to hop (the reference against itself: 1.2e-7, 1.2e-6, 3.1e-6 in cycles 1-3; where its Newton
    search stops the Jacobian has an eigenvalue 1.9), so the tolerance doubles at every landing. A real
    discrepancy (a law switched at another time, a wrong rejoin phase) moves the state by 1e-3 or more; the
    compiled orbit clock shifted by 1e-5 s fails both gaits.
    """
    first, factor = GAIT_STATE_TOL[mode]
    return first * factor ** np.searchsorted(np.asarray(landings, dtype=float), t, side="left")


def _assert_same_run(ref, fast, state_tol=lambda t: np.full(np.shape(t), STATE_TOL)):
    """``state_tol(t)``: the state tolerance at times t [s] (default STATE_TOL everywhere)."""
    assert fast.outcome == ref.outcome
    assert [e.kind for e in fast.events] == [e.kind for e in ref.events]
    for a, b in zip(ref.events, fast.events):
        assert (b.mode_before, b.mode_after) == (a.mode_before, a.mode_after)
        assert abs(b.t - a.t) <= EVENT_TIME_TOL, (a.kind, a.t, b.t)
        np.testing.assert_allclose(b.state, a.state, rtol=0, atol=float(state_tol(np.array([a.t]))[0]))
    assert len(fast) == len(ref)
    np.testing.assert_allclose(fast.t, ref.t, rtol=0, atol=EVENT_TIME_TOL)
    worst = np.max(np.abs(fast.state - ref.state), axis=1) / state_tol(ref.t)
    assert np.all(worst <= 1.0), (float(ref.t[np.argmax(worst)]), float(worst.max()))
    assert fast.mode == ref.mode


def _committed_runs():
    """(id, spec) of every simulation the committed experiments make (sweeps: every point; gaits: the gait run)."""
    out = []
    for path in sorted(EXPERIMENTS.glob("*.yaml")):
        spec = load_spec(path)
        if spec.kind in ("simulate", "gait"):
            out.append((path.stem, spec))
        elif spec.kind == "sweep":
            out += [(f"{path.stem}[{i}]", pt) for i, pt in enumerate(sweep_points(spec, str(path)))]
    return out


COMMITTED = _committed_runs()


def test_every_committed_simulation_is_compared():
    names = {n.split("[")[0] for n, _ in COMMITTED}
    simulating = {p.stem for p in EXPERIMENTS.glob("*.yaml") if load_spec(p).kind in ("simulate", "sweep", "gait")}
    assert names == simulating
    assert {"drop", "slide", "hop", "hop-soft-landing", "hop-amplitudes", "gait", "gait-continuous"} <= names


@pytest.mark.parametrize("name,spec", COMMITTED, ids=[n for n, _ in COMMITTED])
def test_compiled_reproduces_reference(name, spec, hop_runs):
    if name == "hop":
        (_, ref), (_, fast) = hop_runs["RK45"], hop_runs["compiled"]
        setup = None
    else:
        runs = []
        for method in ("RK45", "compiled"):
            setup = build(spec)
            runs.append(simulate(setup.params, setup.controller, setup.initial_state,
                                 replace(setup.options, method=method)))
        ref, fast = runs
    if spec.kind == "gait":
        landings = list(setup.controller.landings)  # the compiled run's, equal to the reference's to 1e-8 s
        assert len(landings) == spec.controller.gait.hops or ref.outcome != "completed"
        _assert_same_run(ref, fast, lambda t: gait_state_tolerance(spec.controller.gait.mode, landings, t))
    else:
        _assert_same_run(ref, fast)
    # along a continuous gait deviations grow from hop to hop (GAIT_STATE_TOL): so does this tolerance
    growth = GAIT_STATE_TOL[spec.controller.gait.mode][1] if spec.kind == "gait" else 1.0
    before = 0
    for a, b in zip(ref.events, fast.events):
        if a.kind == "touchdown":
            np.testing.assert_allclose(b.state, a.state, rtol=0, atol=TOUCHDOWN_STATE_TOL * growth**before,
                                       err_msg=f"touchdown at {a.t}")
            before += 1


def test_reference_driver_is_solve_ivp():
    """A passive fall to touchdown: the stepped reference gives solve_ivp's event and samples."""
    s0 = make_state(y=0.3, theta1=0.81, theta2=1.02, dtheta1=1.0)
    opts = SimulationOptions(t_final=0.6, method="RK45")
    traj = simulate(P, ZeroTorque(), s0, opts)
    touchdown = next(e for e in traj.events if e.kind == "touchdown")

    def foot(t, y):
        return y[1]

    foot.terminal, foot.direction = True, -1.0
    grid = np.arange(0.0, opts.t_final + 0.5 / opts.sample_rate, 1.0 / opts.sample_rate)
    t_eval = np.append(grid[(grid > 0) & (grid < opts.t_final)], opts.t_final)
    sol = solve_ivp(lambda t, y: flight_dynamics(P, y, 0.0)[0], (0.0, opts.t_final), s0, t_eval=t_eval,
                    events=[foot], rtol=opts.rtol, atol=opts.atol)
    assert touchdown.t == pytest.approx(sol.t_events[0][0], abs=1e-14)
    flight_rows = [i for i, m in enumerate(traj.mode) if m is Mode.FLIGHT]
    np.testing.assert_allclose(traj.t[flight_rows][1:-1], sol.t, rtol=0, atol=0)
    np.testing.assert_allclose(traj.state[flight_rows][1:-1], sol.y.T, rtol=0, atol=1e-14)


def test_guard_root_with_equal_signs_at_both_ends_stays_in_the_step():
    """Where rounding leaves a guard with one sign at both ends of the step's dense output, scipy's
    brentq raises; the compiled port returned its blank point 0.0, an absolute time (the event was
    then put at t = 0). Both paths now give the step's end."""
    from twolink.control.laws import constant_law
    from twolink.model.state import MODE_CODE
    from twolink.sim import compiled as c
    from twolink.sim.events import GUARD_TOUCHDOWN
    from twolink.sim.hybrid import _guard_root

    kernel, lp = constant_law(0.0)
    y_old = make_state(y=0.25, theta1=0.81, theta2=1.02)
    Q = np.zeros((8, 4))  # the dense output is y_old over the whole step: the foot stays at 0.25 m
    t_old, t = 2.0, 2.5
    for xa, xb in ((t_old, t), (2.1, 2.4)):
        root = c._brentq(kernel, P.array, lp, MODE_CODE[Mode.FLIGHT], 0, GUARD_TOUCHDOWN, t_old, t - t_old,
                         y_old, Q, xa, xb, np.empty(8), np.empty(LAW_OUT_SIZE))
        assert root == xb
    assert _guard_root(lambda tt: 0.25, t_old, t) == t
    assert _guard_root(lambda tt: tt - 2.2, t_old, t) == pytest.approx(2.2, abs=1e-14)


def test_a_law_failure_mid_phase_leaves_the_work_done_in_the_workspace():
    """phase_advance returning LAW_FAILED stores its step and evaluation counts (the budget reads them).

    The regulator on the 0.3 rad orbit with singular_tol = 0.0734 refuses a torque where |beta|
    falls under 0.0367 (t ~ 0.128 s); run without guards, the phase fails there. Its counts must
    be those of the same phase advanced one step per call up to its last accepted step, plus the
    evaluations of the failing trial step (at most one step's six)."""
    from twolink.model.state import MODE_CODE
    from twolink.sim import compiled as c

    eq = equilibrium(P, PHI)
    reg = StanceRegulator(P, design_regulator(P, eq, [-5.0] * 4), make_orbit(P, PHI, 0.3, allow_under_ground=True),
                          singular_tol=0.0734)
    reg.take_over(0.0, eq.state())
    kernel, lp = reg.compiled_law(Mode.STANCE)
    codes, dirs = np.zeros(0, dtype=np.int64), np.zeros(0)

    def advance(ws, chunk, start):
        return c.phase_advance(kernel, P.array, lp, MODE_CODE[Mode.STANCE], 0, codes, dirs, ws, 1.0, 1.0,
                               1e-9, 1e-9, 0.01, 0.005, chunk, 1e12, 2**62, start)[0]

    def workspace():
        ws = np.zeros(c.WORKSPACE_BASE)
        ws[c._Y:c._Y + 8] = eq.state()
        return ws

    ws = workspace()
    assert advance(ws, 10**6, True) == c.LAW_FAILED
    steps, evals = ws[c._NSTEP], ws[c._NFEV]
    ws, start, last = workspace(), True, None
    while (status := advance(ws, 1, start)) == c.RUNNING:
        start, last = False, (ws[c._NSTEP], ws[c._NFEV])
    assert status == c.LAW_FAILED and last[0] > 10
    assert steps == last[0]
    assert last[1] < evals <= last[1] + 6
