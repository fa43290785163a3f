"""A compiled Dormand-Prince 5(4) integrator for one continuous phase, with dense output and events.

This is scipy's ``RK45`` (the reference method of `twolink.sim.hybrid`) and the event and
``t_eval`` logic of ``solve_ivp`` written in numba, step for step: the same initial step
selection (Hairer, Norsett & Wanner, Sec. II.4), the same error norm and step-size
controller, the same 4th-order dense output (scipy's own coefficient arrays), guards
located by the same Brent method (scipy's ``brentq``, xtol = rtol = 4 eps; its iteration is
`twolink.sim.roots.brent_step`) on the dense interpolant between two accepted steps,
directional and terminal, with the one rule of `twolink.sim.events` that differs from
solve_ivp's, as the reference path has it (a guard
exactly zero at a step's start that leaves zero away from its crossing is searched from the
probe just after the start; ``ws[_Z]`` records the first such guard). It follows the reference
step for step (the compiled torque laws match the Python controllers to ~1e-10, so states
agree to ~1e-8 on one hop; `tests/test_compiled.py` states the tolerances) and returns to
Python only at a located event, at the end
of the phase, at the work budget, or after ``chunk_steps`` steps (for progress reports).

The right-hand side is the model's compiled mode dynamics
(`twolink.model.contact.mode_dynamics_kernel`) with the torque of a compiled control law,
a numba function of signature `LAW_SIGNATURE` supplied by the controller
(``controller.compiled_law(mode)``, see `twolink.sim.controller`), so this layer does not
import the controllers.

Law protocol: ``u = law(pa, lp, t, state, out)`` with ``pa`` the robot parameter array
(`RobotParameters.array`), ``lp`` the law's parameter array, and ``out`` (length
`LAW_OUT_SIZE`) receiving the reference (theta1, theta2, dtheta1, dtheta2) in out[0:4]
(NaN where none), the law's own guard value in out[4] (its ``controller_singular`` guard:
the run ends where it falls through zero; +inf when it has none) and a failure flag in out[5]
(non-zero: the law cannot give a torque here; Python then asks the controller for its
`ControllerFailure`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import types

from ..model.contact import mode_dynamics_kernel
from ..model.jit import jit
from ..model.kinematics import joint_tip_heights
from ..model.parameters import L1, L2, MU_S
from .controller import LAW_OUT_SIZE, LAW_SIGNATURE
from .events import (
    GUARD_CONE_MINUS, GUARD_CONE_PLUS, GUARD_FELL_JOINT, GUARD_FELL_TIP, GUARD_LIFTOFF,
    GUARD_SLIP_STOP, GUARD_TOUCHDOWN, leaves_zero_away, start_probe_time,
)
from .roots import FCUR, XCUR, brent_state, brent_step

__all__ = ["LAW_SIGNATURE", "LAW_OUT_SIZE", "phase_advance"]

_F8 = types.float64[::1]
_LAW = types.FunctionType(LAW_SIGNATURE)

# Status codes of `phase_advance`.
RUNNING, FINISHED, EVENT, BUDGET = 0, 1, 2, 3
STEP_FAILED, LAW_FAILED = -1, -2

# The Dormand-Prince 5(4) pair as scipy's RK45 has it (Dormand & Prince 1980; dense output with
# Shampine's optimum c_6, 1986): the same expressions, so the same doubles, as
# scipy/integrate/_ivp/rk.py (tests/test_compiled.py checks them bit for bit). Written out, not read
# from scipy.integrate, so that a compiled run does not import it (~0.3 s).
_C = np.array([0, 1/5, 3/10, 4/5, 8/9, 1], dtype=float)
_A = np.array([
    [0, 0, 0, 0, 0],
    [1/5, 0, 0, 0, 0],
    [3/40, 9/40, 0, 0, 0],
    [44/45, -56/15, 32/9, 0, 0],
    [19372/6561, -25360/2187, 64448/6561, -212/729, 0],
    [9017/3168, -355/33, 46732/5247, 49/176, -5103/18656],
], dtype=float)
_B = np.array([35/384, 0, 500/1113, 125/192, -2187/6784, 11/84], dtype=float)
_E = np.array([-71/57600, 0, 71/16695, -71/1920, 17253/339200, -22/525, 1/40], dtype=float)
_P = np.array([
    [1, -8048581381/2820520608, 8663915743/2820520608, -12715105075/11282082432],
    [0, 0, 0, 0],
    [0, 131558114200/32700410799, -68118460800/10900136933, 87487479700/32700410799],
    [0, -1754552775/470086768, 14199869525/1410260304, -10690763975/1880347072],
    [0, 127303824393/49829197408, -318862633887/49829197408, 701980252875 / 199316789632],
    [0, -282668133/205662961, 2019193451/616988883, -1453857185/822651844],
    [0, 40617522/29380423, -110615467/29380423, 69997945/29380423],
], dtype=float)
_N_STAGES = 6
_ESTIMATOR_ORDER_PLUS_1 = 5  # the error estimator is of order 4
_ERROR_EXPONENT = -1.0 / _ESTIMATOR_ORDER_PLUS_1
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_EPS = float(np.finfo(float).eps)

# Workspace layout (one float array carries the integrator's state between calls); _Z: the first
# guard whose exact zero at a step's start was no event (`twolink.sim.events`), -1 when none.
_T, _H, _Y, _F, _NFEV, _NSTEP, _K, _Z, _G = 0, 1, 2, 10, 18, 19, 20, 21, 22
WORKSPACE_BASE = _G


@jit
def _evaluate(law, pa, lp, mode, direction, t, y, out):
    """(dy, Fx, Fy, u) at (t, y); out receives the law's reference, guard value and failure flag."""
    u = law(pa, lp, t, y, out)
    dy, fx, fy = mode_dynamics_kernel(pa, y, u, mode, direction)
    return dy, fx, fy, u


@jit
def _guard_value(code, pa, direction, y, fx, fy, out):
    if code == GUARD_TOUCHDOWN:
        return y[1]
    if code == GUARD_CONE_PLUS:
        return pa[MU_S] * fy - fx
    if code == GUARD_CONE_MINUS:
        return pa[MU_S] * fy + fx
    if code == GUARD_SLIP_STOP:
        return direction * y[4]
    if code == GUARD_LIFTOFF:
        return fy
    if code == GUARD_FELL_JOINT or code == GUARD_FELL_TIP:
        y_joint, y_tip = joint_tip_heights(pa[L1], pa[L2], y[1], y[2], y[3])
        return y_joint if code == GUARD_FELL_JOINT else y_tip
    return out[4]


@jit
def _guards_at(law, pa, lp, mode, direction, codes, t, y, out, g):
    """All guard values at (t, y) into g; False when the law failed there."""
    _, fx, fy, _ = _evaluate(law, pa, lp, mode, direction, t, y, out)
    for i in range(codes.size):
        g[i] = _guard_value(codes[i], pa, direction, y, fx, fy, out)
    return out[5] == 0.0


@jit
def _store(ws, at, v):
    """ws[at:at + v.size] = v (an explicit loop: no slice-assignment machinery to compile)."""
    for i in range(v.size):
        ws[at + i] = v[i]


@jit
def _rms_norm(x):
    s = 0.0
    for v in x:
        s += v * v
    return math.sqrt(s) / math.sqrt(x.size)


@jit
def _dense(t_old, h, y_old, Q, t, y):
    """scipy's RkDenseOutput at t into y."""
    x = (t - t_old) / h
    p0 = x
    p1 = p0 * x
    p2 = p1 * x
    p3 = p2 * x
    for i in range(y.size):
        y[i] = h * (Q[i, 0] * p0 + Q[i, 1] * p1 + Q[i, 2] * p2 + Q[i, 3] * p3) + y_old[i]


@jit
def _dense_matrix(K, Q):
    """Q = K^T P, scipy's RkDenseOutput matrix for the last step."""
    for i in range(Q.shape[0]):
        for c in range(4):
            acc = 0.0
            for j in range(K.shape[0]):
                acc += K[j, i] * _P[j, c]
            Q[i, c] = acc


@jit
def _guard_on_dense(law, pa, lp, mode, direction, code, t_old, h, y_old, Q, t, yb, out):
    _dense(t_old, h, y_old, Q, t, yb)
    _, fx, fy, _ = _evaluate(law, pa, lp, mode, direction, t, yb, out)
    return _guard_value(code, pa, direction, yb, fx, fy, out)


@jit
def _brentq(law, pa, lp, mode, direction, code, t_old, h, y_old, Q, xa, xb, yb, out):
    """Root of one guard on the dense output in [xa, xb]: scipy's brentq (xtol = rtol = 4 eps, 100 iterations).

    The iterations are `twolink.sim.roots.brent_step`'s. Where the guard has the same sign at both
    ends on the dense output (scipy's brentq raises there), xb, as `twolink.sim.hybrid._reference_phase` does.
    """
    fpre = _guard_on_dense(law, pa, lp, mode, direction, code, t_old, h, y_old, Q, xa, yb, out)
    fcur = _guard_on_dense(law, pa, lp, mode, direction, code, t_old, h, y_old, Q, xb, yb, out)
    if fpre == 0.0:
        return xa
    if fcur == 0.0:
        return xb
    if np.signbit(fpre) == np.signbit(fcur):
        # scipy raises "f(a) and f(b) must have different signs"; the guard changed sign between the
        # step's end points but not on the dense output (rounding): the event is at the step's end
        return xb
    w = brent_state(xa, fpre, xb, fcur)
    for _ in range(100):
        if brent_step(w, 4.0 * _EPS, 4.0 * _EPS):
            break
        w[FCUR] = _guard_on_dense(law, pa, lp, mode, direction, code, t_old, h, y_old, Q, w[XCUR], yb, out)
    return w[XCUR]


@jit
def _push(rows_t, rows_y, rows_u, rows_f, rows_r, n, t, y, u, fx, fy, out):
    """Append one output row, doubling the buffers when full; returns the (possibly new) buffers."""
    if n == rows_t.size:
        cap = 2 * rows_t.size
        nt = np.empty(cap)
        ny = np.empty((cap, 8))
        nu = np.empty(cap)
        nf = np.empty((cap, 2))
        nr = np.empty((cap, 4))
        for i in range(n):
            nt[i] = rows_t[i]
            nu[i] = rows_u[i]
            for j in range(8):
                ny[i, j] = rows_y[i, j]
            for j in range(2):
                nf[i, j] = rows_f[i, j]
            for j in range(4):
                nr[i, j] = rows_r[i, j]
        rows_t, rows_y, rows_u, rows_f, rows_r = nt, ny, nu, nf, nr
    rows_t[n] = t
    for j in range(8):
        rows_y[n, j] = y[j]
    rows_u[n] = u
    rows_f[n, 0] = fx
    rows_f[n, 1] = fy
    for j in range(4):
        rows_r[n, j] = out[j]
    return rows_t, rows_y, rows_u, rows_f, rows_r


@jit
def _start(law, pa, lp, mode, direction, codes, t_bound, rtol, atol, max_step, dt_sample, ws, out):
    """Initialise the workspace for a phase from (t0, y0) = (ws[_T], ws[_Y:_Y + 8]).

    scipy's RK45 constructor: f0 = f(t0, y0), the initial step of `select_initial_step`, and the
    guard values at the start (as solve_ivp evaluates them). Returns (ok, u, Fx, Fy) at the start.
    """
    n = 8
    t0 = ws[_T]
    y0 = ws[_Y:_Y + n].copy()
    f0, fx, fy, u = _evaluate(law, pa, lp, mode, direction, t0, y0, out)
    if out[5] != 0.0:
        return False, u, fx, fy
    u0, fx0, fy0 = u, fx, fy
    ref = out[0:4].copy()
    g = ws[_G:_G + codes.size]
    for i in range(codes.size):
        g[i] = _guard_value(codes[i], pa, direction, y0, fx, fy, out)
    _store(ws, _F, f0)
    # select_initial_step (order = error estimator order 4), direction +1
    interval = abs(t_bound - t0)
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        scale = atol + abs(y0[i]) * rtol
        d0 += (y0[i] / scale) ** 2
        d1 += (f0[i] / scale) ** 2
    d0 = math.sqrt(d0) / math.sqrt(n)
    d1 = math.sqrt(d1) / math.sqrt(n)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    y1 = np.empty(n)
    for i in range(n):
        y1[i] = y0[i] + h0 * f0[i]
    f1, _, _, _ = _evaluate(law, pa, lp, mode, direction, t0 + h0, y1, out)
    ws[_NFEV] = 2.0
    if out[5] != 0.0:
        return False, u0, fx0, fy0
    d2 = 0.0
    for i in range(n):
        d2 += ((f1[i] - f0[i]) / (atol + abs(y0[i]) * rtol)) ** 2
    d2 = math.sqrt(d2) / math.sqrt(n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / _ESTIMATOR_ORDER_PLUS_1)
    ws[_H] = min(100.0 * h0, h1, interval, max_step)
    # first output sample strictly after t0 (the output grid is k * dt_sample)
    k = math.floor(t0 / dt_sample)
    while k * dt_sample <= t0:
        k += 1
    while k > 0 and (k - 1) * dt_sample > t0:
        k -= 1
    ws[_K] = k
    ws[_Z] = -1.0
    for j in range(4):
        out[j] = ref[j]
    return True, u0, fx0, fy0


@jit(
    types.Tuple((
        types.int64, types.int64, _F8, types.float64[:, ::1], _F8, types.float64[:, ::1], types.float64[:, ::1],
    ))(
        _LAW, _F8, _F8, types.int64, types.int64, types.int64[::1], _F8, _F8,
        types.float64, types.float64, types.float64, types.float64, types.float64, types.float64,
        types.int64, types.float64, types.float64, types.boolean,
    )
)
def phase_advance(
    law, pa, lp, mode, direction, codes, dirs, ws, t_bound, t_final, rtol, atol, max_step, dt_sample,
    chunk_steps, max_rhs_evals, max_steps, start,
):
    """Take up to ``chunk_steps`` accepted RK45 steps from the workspace state.

    Returns (status, event index or -1, rows): output rows (t, state, u, force, reference) at
    the sample times k * dt_sample passed (strictly before t_final), at t_final when reached,
    and, for status EVENT, the located event as the last row. ``ws`` then holds the state
    after the last step (or at the event). The run stops with status BUDGET once the
    phase's right-hand-side evaluations reach ``max_rhs_evals`` or its steps ``max_steps``.

    With ``start`` the phase begins: (t0, y0) are read from ws[_T] and ws[_Y:_Y + 8], the
    integrator is initialised (`_start`) and the first row is the start (with status
    LAW_FAILED when the law cannot give a torque there).
    """
    n = 8
    ng = codes.size
    cap = 64
    rows_t = np.empty(cap)
    rows_y = np.empty((cap, 8))
    rows_u = np.empty(cap)
    rows_f = np.empty((cap, 2))
    rows_r = np.empty((cap, 4))
    nrow = np.int64(0)  # not the literal 0: _push would compile a second specialization for it
    out = np.empty(LAW_OUT_SIZE)
    if start:
        ok, u, fx, fy = _start(law, pa, lp, mode, direction, codes, t_bound, rtol, atol, max_step, dt_sample,
                               ws, out)
        y_start = ws[_Y:_Y + n].copy()
        rows_t, rows_y, rows_u, rows_f, rows_r = _push(rows_t, rows_y, rows_u, rows_f, rows_r, nrow, ws[_T],
                                                       y_start, u, fx, fy, out)
        nrow += 1
        if not ok:
            return LAW_FAILED, -1, rows_t[:nrow], rows_y[:nrow], rows_u[:nrow], rows_f[:nrow], rows_r[:nrow]
    K = np.empty((_N_STAGES + 1, n))
    Q = np.empty((n, 4))
    yb = np.empty(n)
    ys = np.empty(n)
    err = np.empty(n)
    g_new = np.empty(ng)
    t = ws[_T]
    y = ws[_Y:_Y + n].copy()
    f = ws[_F:_F + n].copy()
    h_abs = ws[_H]
    nfev = ws[_NFEV]
    nstep = ws[_NSTEP]
    k_sample = ws[_K]
    g = ws[_G:_G + ng]
    status = RUNNING
    event = -1
    for _ in range(chunk_steps):
        if t == t_bound:
            status = FINISHED
            break
        # ---- scipy RungeKutta._step_impl
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step
        accepted = False
        rejected = False
        failed = False
        y_new = np.empty(n)
        t_new = t
        h = 0.0
        while not accepted:
            if h_abs < min_step:
                failed = True
                break
            h = h_abs
            t_new = t + h
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            # rk_step
            for i in range(n):
                K[0, i] = f[i]
            for s in range(1, _N_STAGES):
                for i in range(n):
                    acc = 0.0
                    for j in range(s):
                        acc += K[j, i] * _A[s, j]
                    ys[i] = y[i] + acc * h
                ks, _, _, _ = _evaluate(law, pa, lp, mode, direction, t + _C[s] * h, ys, out)
                if out[5] != 0.0:
                    ws[_T] = t + _C[s] * h
                    _store(ws, _Y, ys)
                    ws[_NFEV] = nfev + s  # stages 1..s of this trial were evaluated
                    ws[_NSTEP] = nstep
                    return LAW_FAILED, -1, rows_t[:nrow], rows_y[:nrow], rows_u[:nrow], rows_f[:nrow], rows_r[:nrow]
                for i in range(n):
                    K[s, i] = ks[i]
            for i in range(n):
                acc = 0.0
                for j in range(_N_STAGES):
                    acc += K[j, i] * _B[j]
                y_new[i] = y[i] + h * acc
            f_new, fx_new, fy_new, _ = _evaluate(law, pa, lp, mode, direction, t + h, y_new, out)
            if out[5] != 0.0:
                ws[_T] = t + h
                _store(ws, _Y, y_new)
                ws[_NFEV] = nfev + _N_STAGES
                ws[_NSTEP] = nstep
                return LAW_FAILED, -1, rows_t[:nrow], rows_y[:nrow], rows_u[:nrow], rows_f[:nrow], rows_r[:nrow]
            for i in range(n):
                K[_N_STAGES, i] = f_new[i]
            nfev += _N_STAGES
            for i in range(n):
                acc = 0.0
                for j in range(_N_STAGES + 1):
                    acc += K[j, i] * _E[j]
                scale = atol + max(abs(y[i]), abs(y_new[i])) * rtol
                err[i] = acc * h / scale
            error_norm = _rms_norm(err)
            if error_norm < 1.0:
                if error_norm == 0.0:
                    factor = _MAX_FACTOR
                else:
                    factor = min(_MAX_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                h_abs *= max(_MIN_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
                rejected = True
        if failed:
            status = STEP_FAILED
            break
        t_old = t
        y_old = y
        t = t_new
        y = y_new
        f = f_new
        nstep += 1
        finished = t - t_bound >= 0
        # ---- solve_ivp: events on the accepted step
        have_dense = False
        ok = _guards_at(law, pa, lp, mode, direction, codes, t, y, out, g_new)
        if not ok:
            ws[_T] = t
            _store(ws, _Y, y)
            ws[_NFEV] = nfev
            ws[_NSTEP] = nstep
            return LAW_FAILED, -1, rows_t[:nrow], rows_y[:nrow], rows_u[:nrow], rows_f[:nrow], rows_r[:nrow]
        t_end = t
        y_end = y
        for e in range(ng):
            up = g[e] <= 0.0 and g_new[e] >= 0.0
            down = g[e] >= 0.0 and g_new[e] <= 0.0
            if (up and dirs[e] > 0) or (down and dirs[e] < 0) or ((up or down) and dirs[e] == 0):
                if not have_dense:
                    _dense_matrix(K, Q)
                    have_dense = True
                lo = t_old
                if g[e] == 0.0:  # a zero at the start is no crossing when the guard leaves it away (events.py)
                    tp = start_probe_time(t_old, t)
                    gp = _guard_on_dense(law, pa, lp, mode, direction, codes[e], t_old, t - t_old, y_old, Q, tp, yb,
                                         out)
                    if leaves_zero_away(gp, dirs[e]):
                        lo = tp
                        if ws[_Z] < 0.0:
                            ws[_Z] = e
                root = _brentq(law, pa, lp, mode, direction, codes[e], t_old, t - t_old, y_old, Q, lo, t, yb, out)
                if event < 0 or root < t_end:
                    event = e
                    t_end = root
        for i in range(ng):
            g[i] = g_new[i]
        if event >= 0:
            y_end = np.empty(n)
            _dense(t_old, t - t_old, y_old, Q, t_end, y_end)
            status = EVENT
        # ---- output samples in (t_old, t_end], before t_final; t_final itself when reached
        while k_sample * dt_sample <= t_end and k_sample * dt_sample < t_final:
            if not have_dense:
                _dense_matrix(K, Q)
                have_dense = True
            ts = k_sample * dt_sample
            _dense(t_old, t - t_old, y_old, Q, ts, yb)
            _, fx, fy, u = _evaluate(law, pa, lp, mode, direction, ts, yb, out)
            rows_t, rows_y, rows_u, rows_f, rows_r = _push(rows_t, rows_y, rows_u, rows_f, rows_r, nrow, ts, yb, u, fx, fy, out)
            nrow += 1
            k_sample += 1
        if t_end >= t_final:
            if not have_dense:
                _dense_matrix(K, Q)
                have_dense = True
            _dense(t_old, t - t_old, y_old, Q, t_final, yb)
            _, fx, fy, u = _evaluate(law, pa, lp, mode, direction, t_final, yb, out)
            rows_t, rows_y, rows_u, rows_f, rows_r = _push(rows_t, rows_y, rows_u, rows_f, rows_r, nrow, t_final, yb, u, fx, fy, out)
            nrow += 1
        if status == EVENT:
            _, fx, fy, u = _evaluate(law, pa, lp, mode, direction, t_end, y_end, out)
            rows_t, rows_y, rows_u, rows_f, rows_r = _push(rows_t, rows_y, rows_u, rows_f, rows_r, nrow, t_end, y_end, u, fx, fy, out)
            nrow += 1
            t = t_end
            y = y_end
            break
        if finished:
            status = FINISHED
            break
        if nfev >= max_rhs_evals or nstep >= max_steps:
            status = BUDGET
            break
    ws[_T] = t
    ws[_H] = h_abs
    _store(ws, _Y, y)
    _store(ws, _F, f)
    ws[_NFEV] = nfev
    ws[_NSTEP] = nstep
    ws[_K] = k_sample
    return status, event, rows_t[:nrow], rows_y[:nrow], rows_u[:nrow], rows_f[:nrow], rows_r[:nrow]
