"""The Rerun recording: the file verifies with the rerun CLI and holds the documented entities."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from twolink.outputs.recording import MODE_CODES, TIMELINE, mass_radii, write_recording

RERUN = Path(sys.executable).parent / "rerun"

ROBOT = ["/robot/links", "/robot/masses", "/robot/com", "/robot/com_path", "/robot/contact_force", "/world/ground"]
SERIES = [f"/states/{n}" for n in ("x", "y", "theta1", "theta2", "dx", "dy", "dtheta1", "dtheta2")]
FORCES = ["/forces/Fx", "/forces/Fy", "/forces/cone_margin", "/control/u", "/mode"]


@pytest.fixture(scope="module")
def rrd(tmp_path_factory, traj, params) -> Path:
    path = tmp_path_factory.mktemp("rec") / "recording.rrd"
    assert write_recording(path, traj, params, recording_name="test run") == path
    return path


def chunks_of(path: Path, entity: str, *, static: bool = False) -> list[pa.RecordBatch]:
    """Record batches of ``entity``'s temporal (or static) chunks."""
    store = RrdReader(path).store()
    return [c.to_record_batch() for c in store.stream() if c.entity_path == entity and c.is_static == static]


def sim_times(batch: pa.RecordBatch) -> np.ndarray:
    """``sim_time`` column of a chunk in seconds."""
    return batch.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9


def hermetic_env(tmp_path: Path) -> dict[str, str]:
    """Environment for the rerun CLI: private config/data dirs with analytics disabled."""
    config = tmp_path / "xdg_config"
    data = tmp_path / "xdg_data"
    (config / "rerun").mkdir(parents=True, exist_ok=True)
    (config / "rerun" / "analytics.json").write_text(
        json.dumps(
            {
                "analytics_enabled": False,
                "analytics_id": "0" * 32,
                "metadata": {},
                "config_file_path": str(config / "rerun" / "analytics.json"),
                "data_dir_path": str(data / "rerun" / "analytics"),
            }
        )
    )
    return {**os.environ, "XDG_CONFIG_HOME": str(config), "XDG_DATA_HOME": str(data)}


@pytest.mark.skipif(not RERUN.exists(), reason="rerun executable not installed next to python")
def test_rrd_verify(rrd, tmp_path):
    res = subprocess.run(
        [str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60, env=hermetic_env(tmp_path)
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_entities_present(rrd):
    reader = RrdReader(rrd)
    (recording,) = reader.recordings()
    assert recording.application_id == "twolink"
    assert len(reader.blueprints()) == 1
    schema = reader.store().schema()
    paths = set(schema.entity_paths())
    missing = set(ROBOT + SERIES + FORCES + ["/events"]) - paths
    assert not missing, missing
    assert not any(p.startswith("/reference") for p in paths)  # no reference in a passive run
    assert [c.name for c in schema.index_columns()] == [TIMELINE]


def test_robot_geometry(rrd, traj, params):
    (batch,) = chunks_of(rrd, "/robot/masses")
    np.testing.assert_allclose(sim_times(batch), traj.t, atol=1e-9)
    pts = np.array(batch.column("Points2D:positions").to_pylist())  # (N, 3, 2), float32
    assert pts.shape == (len(traj), 3, 2)
    np.testing.assert_allclose(pts[:, 0], traj.state[:, :2], atol=1e-6)  # the foot
    l1 = np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1)
    np.testing.assert_allclose(l1, params.l1, rtol=1e-5)
    (style,) = chunks_of(rrd, "/robot/masses", static=True)
    np.testing.assert_allclose(style.column("Points2D:radii").to_pylist()[0], mass_radii(params), rtol=1e-6)
    (links,) = chunks_of(rrd, "/robot/links")
    assert len(links.column("LineStrips2D:strips").to_pylist()[0][0]) == 3


def test_forces_and_mode(rrd, traj, params):
    (fy,) = chunks_of(rrd, "/forces/Fy")
    np.testing.assert_allclose(np.concatenate(fy.column("Scalars:scalars").to_pylist()), traj.force[:, 1])
    (arrow,) = chunks_of(rrd, "/robot/contact_force")
    vec = np.array(arrow.column("Arrows2D:vectors").to_pylist())[:, 0]
    np.testing.assert_allclose(vec * params.total_mass * params.g, traj.force, rtol=1e-5, atol=1e-4)
    (margin,) = chunks_of(rrd, "/forces/cone_margin")
    on_ground = np.array([m.value != "flight" for m in traj.mode])
    assert margin.num_rows == on_ground.sum()
    (mode,) = chunks_of(rrd, "/mode")
    codes = np.concatenate(mode.column("Scalars:scalars").to_pylist())
    np.testing.assert_array_equal(codes, [MODE_CODES[m] for m in traj.mode])


def test_event_log(rrd, traj):
    (batch,) = chunks_of(rrd, "/events")
    texts = [t[0] for t in batch.column("TextLog:text").to_pylist()]
    assert len(texts) == len(traj.events)
    np.testing.assert_allclose(sim_times(batch), [e.t for e in traj.events], atol=1e-9)
    for text, e in zip(texts, traj.events):
        assert text.startswith(f"{e.kind}:")
        if e.mode_after is not None:
            assert e.mode_after.value in text
    assert batch.column("TextLog:level").to_pylist()[-1] == ["WARN"]  # the fall ends the run


def test_reference_series(tmp_path, traj, params):
    ref = np.full((len(traj), 4), np.nan)
    ref[10:20] = 1.0
    path = write_recording(
        tmp_path / "ref.rrd", dataclasses.replace(traj, reference=ref), params, recording_name="ref"
    )
    paths = set(RrdReader(path).store().schema().entity_paths())
    assert {"/reference/theta1", "/reference/dtheta2"} <= paths
    (batch,) = chunks_of(path, "/reference/theta1")
    assert batch.num_rows == 10
