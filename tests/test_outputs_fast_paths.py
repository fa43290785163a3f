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
