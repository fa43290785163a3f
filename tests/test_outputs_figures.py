"""Figures are built from the trajectory's own data, with the expected panels and labels."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from twolink.control.base import ZeroTorque
from twolink.model.kinematics import positions
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode, make_state
from twolink.outputs import figures
from twolink.outputs.figures import (
    configuration_figure,
    forces_figure,
    forces_time_figure,
    frames_figure,
    save_figure,
    sweep_figure,
)
from twolink.sim.hybrid import SimulationOptions, simulate
from twolink.sim.trajectory import Event, Trajectory

TWO_PI = 2 * np.pi


@pytest.fixture(scope="module")
def p() -> RobotParameters:
    return RobotParameters()


@pytest.fixture(scope="module")
def dropped(p) -> Trajectory:
    """The passive robot dropped from 0.3 m: flight, touchdown into slide, then it falls."""
    return simulate(p, ZeroTorque(), make_state(y=0.3, theta1=0.81, theta2=1.02), SimulationOptions(t_final=1.0))


def hop_like() -> Trajectory:
    """Synthetic stance -> slide -> flight -> stance run: theta1 +2 pi and theta2 -2 pi in flight."""
    t = np.linspace(0.0, 2.0, 201)
    t = np.sort(np.concatenate([t, [0.6, 1.0, 1.5]]))  # duplicate samples at the events
    s = np.clip((t - 1.0) / 0.5, 0.0, 1.0)
    th1 = 0.5 + 0.3 * np.sin(7 * t) + TWO_PI * s
    th2 = 2.0 - 0.6 * np.sin(7 * t) - TWO_PI * s
    state = np.zeros((len(t), 8))
    state[:, 0] = np.where(t < 0.6, 0.0, 0.1 * (t - 0.6))
    state[:, 1] = np.where((t > 1.0) & (t < 1.5), (t - 1.0) * (1.5 - t), 0.0)
    state[:, 2], state[:, 3] = th1, th2
    mode = [Mode.STANCE if tt < 0.6 or tt >= 1.5 else Mode.SLIDE if tt < 1.0 else Mode.FLIGHT for tt in t]
    for k in range(1, len(t)):  # the earlier of two equal-time samples keeps the old mode
        if t[k] == t[k - 1]:
            mode[k - 1] = mode[k - 2]
    ref = np.full((len(t), 4), np.nan)
    ref[t < 1.0, 0] = 0.5 + 0.3 * np.sin(7 * t[t < 1.0])
    ref[t < 1.0, 1] = 2.0 - 0.6 * np.sin(7 * t[t < 1.0])
    ref[t >= 1.5, 0] = 0.5 + TWO_PI
    ref[t >= 1.5, 1] = 2.0 - TWO_PI
    flight = np.array([m is Mode.FLIGHT for m in mode])
    force = np.zeros((len(t), 2))
    force[~flight, 0] = 30 * np.sin(7 * t[~flight])
    force[~flight, 1] = 150 + 50 * np.cos(7 * t[~flight])
    events = [
        Event(0.0, "start", None, Mode.STANCE, state[0]),
        Event(0.6, "cone_exit", Mode.STANCE, Mode.SLIDE, state[0]),
        Event(1.0, "liftoff", Mode.SLIDE, Mode.FLIGHT, state[0]),
        Event(1.5, "touchdown", Mode.FLIGHT, Mode.STANCE, state[0]),
    ]
    return Trajectory(t, state, mode, 5 * np.sin(3 * t), force, ref, events, "completed")


def lines_labelled(ax, label):
    return [ln for ln in ax.get_lines() if ln.get_label() == label]


def legend_texts(fig: Figure) -> list[str]:
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


# --------------------------------------------------------------------------- helpers


def test_wrap_breaks_line_and_stays_in_range():
    t = np.linspace(0, 1, 101)
    a = -1.0 + 4 * np.pi * t  # crosses 0 and 2 pi
    tw, w = figures._wrap(t, a)
    finite = np.isfinite(w)
    assert np.all((w[finite] >= 0) & (w[finite] < TWO_PI))
    assert np.isnan(w).sum() == 2
    assert np.all(np.diff(tw) >= 0)
    # no vertical segment: between consecutive finite points the jump is small
    segs = np.split(w, np.flatnonzero(np.isnan(w)))
    for seg in segs:
        seg = seg[np.isfinite(seg)]
        assert np.all(np.abs(np.diff(seg)) < 0.5)
    # original samples survive unchanged (mod 2 pi)
    original = np.isin(tw, t)
    np.testing.assert_array_equal(tw[original], t)
    np.testing.assert_allclose(w[original], np.mod(a, TWO_PI))
    # the inserted points carry the curve to the window edges at the crossing
    assert np.isclose(w[finite].max(), TWO_PI) and w[finite].min() == 0.0


def test_wrap_without_crossing_is_plain_mod():
    t = np.linspace(0, 1, 11)
    tw, w = figures._wrap(t, 7.0 + 0 * t)
    np.testing.assert_array_equal(tw, t)
    np.testing.assert_allclose(w, 7.0 - TWO_PI)


def test_mode_spans_cover_run(dropped):
    spans = figures._mode_spans(dropped)
    assert [m for *_, m in spans] == [Mode.FLIGHT, Mode.SLIDE]
    assert spans[0][0] == dropped.t[0] and spans[-1][1] == dropped.t[-1]
    assert spans[0][1] == pytest.approx(dropped.events[1].t)


# --------------------------------------------------------------------------- figures


def test_configuration_figure_uses_state(dropped):
    fig = configuration_figure(dropped, title="drop")
    assert isinstance(fig, Figure)
    axes = fig.axes
    assert len(axes) == 3
    assert [ax.get_ylabel() for ax in axes] == [r"$\theta_1$ [rad]", r"$\theta_2$ [rad]", r"foot $x$ [m]"]
    assert axes[-1].get_xlabel() == "t [s]"
    for ax, col in zip(axes, (2, 3, 0)):
        (line,) = lines_labelled(ax, "simulated")
        np.testing.assert_array_equal(line.get_xdata(), dropped.t)
        np.testing.assert_array_equal(line.get_ydata(), dropped.state[:, col])
    texts = legend_texts(fig)
    assert {"simulated", "flight", "slide", "touchdown"} <= set(texts)
    assert "stance (foot pinned)" not in texts  # only modes present
    assert "desired orbit" not in texts  # reference is all NaN for ZeroTorque
    assert fig.get_suptitle() == "drop"


def test_configuration_figure_reference_dashed_and_split():
    tr = hop_like()
    fig = configuration_figure(tr, reference_after="equilibrium")
    ax1 = fig.axes[0]
    (before,) = lines_labelled(ax1, "desired orbit")
    (after,) = lines_labelled(ax1, "equilibrium")
    for ln in (before, after):
        assert ln.get_linestyle() == "--"
    yb, ya = np.asarray(before.get_ydata()), np.asarray(after.get_ydata())
    np.testing.assert_array_equal(yb[np.isfinite(yb)], tr.reference[tr.t < 1.0, 0])
    np.testing.assert_array_equal(ya[np.isfinite(ya)], tr.reference[tr.t >= 1.5, 0])
    assert {"liftoff", "touchdown", "stance (foot pinned)", "slide", "flight"} <= set(legend_texts(fig))


def test_configuration_figure_wrap():
    tr = hop_like()
    fig = configuration_figure(tr, wrap=True)
    for ax, col in zip(fig.axes[:2], (2, 3)):
        (line,) = lines_labelled(ax, "simulated")
        y = np.asarray(line.get_ydata(), dtype=float)
        finite = y[np.isfinite(y)]
        assert np.all((finite >= 0) & (finite < TWO_PI))
        assert np.isnan(y).any()  # broken at the wrap, no vertical line
        assert np.nanmax(np.abs(np.diff(y))) < 1.0
        # every sample of the run appears, wrapped
        assert np.isin(np.mod(tr.state[:, col], TWO_PI), y).all()
        (ref,) = lines_labelled(ax, "desired orbit")
        r = np.asarray(ref.get_ydata(), dtype=float)
        assert np.all((r[np.isfinite(r)] >= 0) & (r[np.isfinite(r)] < TWO_PI))
    # x is never wrapped
    (xline,) = lines_labelled(fig.axes[2], "simulated")
    np.testing.assert_array_equal(xline.get_ydata(), tr.state[:, 0])


def test_frames_figure(dropped, p):
    fig = frames_figure(dropped, p, spacing=0.08, title="frames")
    ax = fig.axes[0]
    assert len(fig.axes) == 2  # robot axes and colorbar
    assert fig.axes[1].get_ylabel() == "t [s]"
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert ax.get_aspect() == 1.0
    times = np.arange(0, dropped.t[-1] + 1e-12, 0.08)
    # one polyline foot-joint-tip per frame, plus the ground and the foot path
    robots = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 3]
    assert len(robots) == len(times)
    q0 = positions(p, dropped.state[0])
    np.testing.assert_allclose(robots[0].get_xdata(), [q0.foot[0], q0.joint[0], q0.tip[0]])
    np.testing.assert_allclose(robots[0].get_ydata(), [q0.foot[1], q0.joint[1], q0.tip[1]])
    (path,) = lines_labelled(ax, "foot path")
    np.testing.assert_array_equal(path.get_ydata(), dropped.state[:, 1])
    # mass dots sized by mass
    sizes = ax.collections[0].get_sizes()
    assert sizes[0] < sizes[1] == sizes[2]


def test_frames_figure_window_and_interpolation(p):
    tr = hop_like()
    fig = frames_figure(tr, p, spacing=0.25, t_start=0.5, t_end=1.5)
    robots = [ln for ln in fig.axes[0].get_lines() if len(ln.get_xdata()) == 3]
    assert len(robots) == 5  # 0.5, 0.75, 1.0, 1.25, 1.5
    s = figures._interpolate_states(tr, np.array([0.5, 0.505, 1.0]))
    i = np.searchsorted(tr.t, 0.5)
    np.testing.assert_allclose(s[0], tr.state[i])
    np.testing.assert_allclose(s[1], 0.5 * (tr.state[i] + tr.state[i + 1]))


def test_forces_figure(p):
    th = np.linspace(0, TWO_PI, 50)
    curves = [("small", -20 + 10 * np.sin(th), 150 + 30 * np.cos(th)), ("large", 60 * np.sin(th), 100 + 150 * np.cos(th))]
    fig = forces_figure(curves, p, title="cone")
    (ax,) = fig.axes
    assert ax.get_xlabel() == r"$F_x$ [N]" and ax.get_ylabel() == r"$F_y$ [N]"
    for label, fx, fy in curves:
        (ln,) = lines_labelled(ax, label)
        np.testing.assert_array_equal(ln.get_xdata(), fx)
        np.testing.assert_array_equal(ln.get_ydata(), fy)
    (cone,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("cone")]
    assert cone.get_linestyle() == "-."
    np.testing.assert_allclose(cone.get_ydata(), np.abs(cone.get_xdata()) / p.mu_s)
    assert lines_labelled(ax, r"$F_y = 0$")
    assert {"small", "large"} <= set(legend_texts(fig))
    assert ax.get_ylim()[0] < -50  # the large curve's negative Fy is visible


def test_forces_time_figure(dropped, p):
    fig = forces_time_figure(dropped, p)
    axes = fig.axes
    assert len(axes) == 4
    assert [ax.get_ylabel() for ax in axes] == [r"$F_x$ [N]", r"$F_y$ [N]", r"$\mu_s F_y - |F_x|$ [N]", r"$u$ [N m]"]
    expected = [
        dropped.force[:, 0],
        dropped.force[:, 1],
        p.mu_s * dropped.force[:, 1] - np.abs(dropped.force[:, 0]),
        dropped.u,
    ]
    for ax, y in zip(axes, expected):
        data = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == len(dropped.t)]
        assert len(data) == 1
        np.testing.assert_allclose(data[0].get_ydata(), y)
    assert {"flight", "slide", "touchdown"} <= set(legend_texts(fig))


def test_sweep_figure():
    values = [0.3, 0.1, 0.2, 0.4]
    outcomes = ["hop", "slide", "slide", "fell"]
    metric = [1.2, None, np.nan, 0.9]
    fig = sweep_figure(values, outcomes, metric, parameter_label="amplitude [rad]", metric_label="take-off [s]")
    top, bottom = fig.axes
    assert bottom.get_xlabel() == "amplitude [rad]" and bottom.get_ylabel() == "take-off [s]"
    assert [t.get_text() for t in top.get_yticklabels()] == ["slide", "hop", "fell"]  # order by value
    pts = np.concatenate([c.get_offsets() for c in bottom.collections])
    assert sorted(map(tuple, pts)) == [(0.3, 1.2), (0.4, 0.9)]
    assert len(sweep_figure(values, outcomes, None, parameter_label="a", metric_label="m").axes) == 1


def test_save_figure_writes_png(tmp_path, dropped, p):
    out = save_figure(forces_time_figure(dropped, p), tmp_path / "sub" / "f.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 5000
