"""The fast paths of the outputs (issue 9): Arrow columns built from buffers, no pandas import.

``pa.array`` and ``to_numpy`` import pandas when it is installed (about 0.3 s of a run);
`twolink.outputs.dataset` builds and reads its columns from the buffers instead. These tests
check that the result is the same as pyarrow's own conversion and that pandas stays unloaded.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from twolink.outputs import dataset as ds

ROOT = Path(__file__).resolve().parents[1]


def test_float_array_equals_pyarrows_conversion() -> None:
    values = np.array([0.0, -1.5, np.nan, np.inf, 1e-300])
    built = ds.float_array(values)
    assert built.type == pa.float64() and built.null_count == 0  # NaN stays a value, as in pa.array
    np.testing.assert_array_equal(built.to_numpy(), pa.array(values).to_numpy())
    strided = np.arange(12.0).reshape(3, 4)[:, 1]  # not contiguous: copied
    np.testing.assert_array_equal(ds.float_array(strided).to_numpy(), [1.0, 5.0, 9.0])
    assert len(ds.float_array(np.empty(0))) == 0


def test_string_array_equals_pyarrows_conversion() -> None:
    values = ["stance", "slide", "", "flight", "θ₁"]
    assert ds.string_array(values).equals(pa.array(values, type=pa.string()))
    assert ds.string_array([]).equals(pa.array([], type=pa.string()))


def test_column_array_reads_slices_chunks_and_nulls() -> None:
    base = pa.array(np.arange(10.0))
    np.testing.assert_array_equal(ds.column_array(base.slice(3, 4)), [3.0, 4.0, 5.0, 6.0])  # an offset
    chunked = pa.chunked_array([base.slice(0, 2), base.slice(7, 3)])
    np.testing.assert_array_equal(ds.column_array(chunked), [0.0, 1.0, 7.0, 8.0, 9.0])
    with_null = pa.array([1.0, None, 3.0])
    np.testing.assert_array_equal(ds.column_array(with_null), [1.0, np.nan, 3.0])
    np.testing.assert_array_equal(ds.column_array(pa.array([1, 2], type=pa.int64())), [1.0, 2.0])
    assert ds.column_array(pa.chunked_array([], type=pa.float64())).shape == (0,)


PROBE = """\
import sys
import numpy as np
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.outputs import dataset as ds
from twolink.sim.trajectory import Trajectory
n = 5
traj = Trajectory(t=np.linspace(0, 1, n), state=np.random.default_rng(0).normal(size=(n, 8)),
                  mode=[Mode.STANCE, Mode.SLIDE, Mode.SLIDE, Mode.FLIGHT, Mode.STANCE], u=np.ones(n),
                  force=np.zeros((n, 2)), reference=np.full((n, 4), 0.5), events=[], outcome="completed",
                  message="")
table = ds.write_trajectory(sys.argv[1], traj, RobotParameters())
back = ds.trajectory_from_table(ds.read_trajectory(sys.argv[1]))
assert np.array_equal(back.state, traj.state) and back.mode == traj.mode
print("pandas" in sys.modules)
"""


def test_dataset_round_trip_does_not_import_pandas(tmp_path: Path) -> None:
    pytest.importorskip("pandas")  # without pandas installed there is nothing to avoid
    out = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path / "t.parquet")], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"], "writing or reading the dataset imported pandas"


# --------------------------------------------------------------------------- figures: one draw, measured margins


@pytest.fixture(scope="module")
def dropped():
    from twolink.control.base import ZeroTorque
    from twolink.model.parameters import RobotParameters
    from twolink.model.state import make_state
    from twolink.sim.hybrid import SimulationOptions, simulate

    p = RobotParameters()
    return p, simulate(p, ZeroTorque(), make_state(y=0.3, theta1=0.81, theta2=1.02), SimulationOptions(t_final=1.0))


def _inside(inner, outer, tol: float = 0.5) -> bool:
    return (inner.x0 >= outer.x0 - tol and inner.y0 >= outer.y0 - tol and inner.x1 <= outer.x1 + tol
            and inner.y1 <= outer.y1 + tol)


def test_margin_layout_fits_wide_tick_labels_legend_and_title(dropped) -> None:
    import dataclasses

    from twolink.outputs.figures import MarginLayout, forces_time_figure

    p, traj = dropped
    wide = dataclasses.replace(traj, force=traj.force * 1000.0 - 123456.0)  # tick labels like -123000
    fig = forces_time_figure(wide, p, title="a title")
    assert isinstance(fig.get_layout_engine(), MarginLayout)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    axes = fig.axes
    decorations = [ax.yaxis.get_tightbbox(r) for ax in axes]
    assert all(_inside(d, fig.bbox) for d in decorations)
    bottom_axis = axes[-1].xaxis.get_tightbbox(r)
    legend = fig.legends[0].get_window_extent(r)
    assert _inside(legend, fig.bbox) and legend.y1 <= bottom_axis.y0  # the legend below the t axis
    title = fig._suptitle.get_window_extent(r)
    assert _inside(title, fig.bbox) and title.y0 >= decorations[0].y1  # the title above the top panel
    for upper, lower in zip(axes, decorations[1:]):
        assert lower.y1 <= upper.bbox.y0  # a panel's labels stay below the panel above
    assert min(d.x0 for d in decorations) < 0.25 * fig.bbox.width  # and the panels use the width


def test_frames_colorbar_label_inside_and_one_draw_per_save(dropped, tmp_path: Path, monkeypatch) -> None:
    from matplotlib.figure import Figure

    from twolink.outputs.figures import frames_figure, save_figure

    p, traj = dropped
    fig = frames_figure(traj, p, spacing=0.08)
    draws = []
    real_draw = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, renderer: (draws.append(1), real_draw(self, renderer))[1])
    save_figure(fig, tmp_path / "frames.png")
    assert len(draws) == 1  # Figure.savefig would lay the figure out in a draw of its own first
    fig = frames_figure(traj, p, spacing=0.08)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax, cax = fig.axes
    for box in (ax.yaxis.get_tightbbox(r), ax.xaxis.get_tightbbox(r), ax.title.get_window_extent(r),
                cax.yaxis.get_tightbbox(r)):
        assert _inside(box, fig.bbox)
    assert cax.bbox.x0 > ax.yaxis.get_tightbbox(r).x1 and cax.bbox.x0 > ax.bbox.x1  # the colorbar beside the axes
