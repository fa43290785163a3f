"""The Rerun recording: the file verifies with the rerun CLI, its blueprint has the documented
views, and the values read back from the ``.rrd`` are the trajectory's."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from twolink.model.kinematics import positions
from twolink.model.state import Mode
from twolink.outputs.recording import (
    DASH_ON,
    MODE_CODES,
    TIMELINE,
    RunLogger,
    dash_colors,
    log_run,
    mass_radii,
    mode_changes,
    write_recording,
)

RERUN = Path(sys.executable).parent / "rerun"

ROBOT = [
    "/robot/links", "/robot/masses", "/robot/com", "/robot/com_path", "/robot/contact_force", "/robot/phase",
    "/world/ground",
]
SERIES = ["/angles/theta1", "/angles/theta2", "/rates/dtheta1", "/rates/dtheta2", "/position/x", "/position/y",
          "/position/com_x", "/position/com_y", "/velocity/dx", "/velocity/dy"]
FORCES = ["/forces/Fx", "/forces/Fy", "/forces/cone_margin", "/control/u", "/mode", "/phase"]
REFERENCES = ["/angles/theta1_ref", "/angles/theta2_ref", "/rates/dtheta1_ref", "/rates/dtheta2_ref"]

# name -> (view class, origin, entities the view must show, entities it must not show)
VIEWS = {
    "Robot": ("2D", "/", ROBOT, ["/angles/theta1"]),
    "Angles": ("TimeSeries", "/angles", ["/angles/theta1", "/angles/theta2"], ["/rates/dtheta1", "/position/x"]),
    "Rates": ("TimeSeries", "/rates", ["/rates/dtheta1", "/rates/dtheta2"], ["/angles/theta1", "/position/x"]),
    "Foot position": ("TimeSeries", "/position", ["/position/x", "/position/y", "/position/com_x",
                                                  "/position/com_y"], ["/angles/theta1", "/velocity/dx"]),
    "Foot velocity": ("TimeSeries", "/velocity", ["/velocity/dx", "/velocity/dy"], ["/position/x"]),
    "Ground force": ("TimeSeries", "/forces", ["/forces/Fx", "/forces/Fy", "/forces/cone_margin"], ["/control/u"]),
    "Torque and mode": ("TimeSeries", "/", ["/control/u", "/mode"], ["/forces/Fx", "/angles/theta1"]),
    "Phase": ("StateTimeline", "/phase", ["/phase"], ["/mode"]),
    "Events": ("TextLog", "/events", ["/events"], ["/phase"]),
}


@pytest.fixture(scope="module")
def rrd(tmp_path_factory, traj, params) -> Path:
    path = tmp_path_factory.mktemp("rec") / "recording.rrd"
    assert write_recording(path, traj, params, recording_name="test run") == path
    return path


@pytest.fixture(scope="module")
def ref_traj(traj):
    """The drop with a made-up reference: defined on two stretches, a turn away from the state on one."""
    ref = np.full((len(traj), 4), np.nan)
    assert len(traj) > 80
    ref[10:40] = traj.state[10:40][:, [2, 3, 6, 7]] + [0.1, -0.1, 1.0, -1.0]
    ref[50:80] = traj.state[50:80][:, [2, 3, 6, 7]] + [2 * np.pi + 0.2, -2 * np.pi - 0.2, 0.5, 0.5]
    return dataclasses.replace(traj, reference=ref)


@pytest.fixture(scope="module")
def ref_rrd(tmp_path_factory, ref_traj, params) -> Path:
    return write_recording(tmp_path_factory.mktemp("ref") / "ref.rrd", ref_traj, params, recording_name="ref")


def chunks_of(path: Path, entity: str, *, static: bool = False) -> list[pa.RecordBatch]:
    """Record batches of ``entity``'s temporal (or static) chunks."""
    store = RrdReader(path).store()
    return [c.to_record_batch() for c in store.stream() if c.entity_path == entity and c.is_static == static]


def last_static(path: Path, entity: str) -> pa.RecordBatch:
    """The static row of ``entity`` logged last (a static log replaces the ones before it)."""
    batch = chunks_of(path, entity, static=True)[-1]
    return batch.slice(batch.num_rows - 1)


def sim_times(batch: pa.RecordBatch) -> np.ndarray:
    """``sim_time`` column of a chunk in seconds."""
    return batch.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9


def series(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] and scalars of ``entity``, over all its temporal chunks, in time order."""
    batches = chunks_of(path, entity)
    t = np.concatenate([sim_times(b) for b in batches])
    v = np.concatenate([np.concatenate(b.column("Scalars:scalars").to_pylist()) for b in batches])
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def blueprint_views(path: Path) -> dict[str, dict]:
    """The views of the ``.rrd``'s blueprint: name -> class, origin, contents query, linked time axis."""
    reader = RrdReader(path)
    (entry,) = reader.blueprints()
    rows: dict[str, dict] = {}
    for chunk in reader.store(store=entry).stream():
        batch = chunk.to_record_batch()
        cols = {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n}
        rows.setdefault(chunk.entity_path, {}).update(cols)
    views = {}
    for entity, cols in rows.items():
        if "ViewBlueprint:class_identifier" in cols:
            views[cols["ViewBlueprint:display_name"][0]] = {
                "class": cols["ViewBlueprint:class_identifier"][0],
                "origin": cols["ViewBlueprint:space_origin"][0],
                "query": rows.get(f"{entity}/ViewContents", {}).get("ViewContents:query", ["$origin/**"]),
                "time_link": rows.get(f"{entity}/TimeAxis", {}).get("TimeAxis:link"),
            }
    return views


def shown_by(view: dict, entity: str) -> bool:
    """Whether ``view``'s contents query (rerun's ``+``/``-`` path rules, last match wins) includes ``entity``."""
    origin = view["origin"].rstrip("/")
    shown = False
    for rule in view["query"]:
        sign, _, pattern = rule.strip().rpartition(" ")
        pattern = pattern.replace("$origin", origin)
        if pattern.endswith("/**"):
            hit = entity == pattern[:-3] or entity.startswith(pattern[:-3] + "/")
        else:
            hit = entity == pattern
        if hit:
            shown = sign != "-"
    return shown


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
def test_rrd_verify(rrd, ref_rrd, tmp_path):
    res = subprocess.run(
        [str(RERUN), "rrd", "verify", str(rrd), str(ref_rrd)],
        capture_output=True, text=True, timeout=60, env=hermetic_env(tmp_path),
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
    assert not any(p.endswith("_ref") for p in paths)  # no reference in a passive run
    assert [c.name for c in schema.index_columns()] == [TIMELINE]


def test_blueprint_views(rrd):
    """Angles, rates and positions each have their own view; robot, forces, torque, phases, events stay."""
    views = blueprint_views(rrd)
    assert set(views) == set(VIEWS)
    for name, (cls, origin, shown, hidden) in VIEWS.items():
        view = views[name]
        assert (view["class"], view["origin"]) == (cls, origin), name
        assert all(shown_by(view, e) for e in shown), (name, view["query"])
        assert not any(shown_by(view, e) for e in hidden), (name, view["query"])
        if cls in ("TimeSeries", "StateTimeline"):
            assert view["time_link"] == [2], name  # LinkToGlobal: one zoom for every time axis
    with_refs = {n: v for n, v in views.items() if any(shown_by(v, r) for r in REFERENCES)}
    assert set(with_refs) == {"Angles", "Rates"}
    assert all(shown_by(views["Angles"], r) for r in REFERENCES[:2])
    assert all(shown_by(views["Rates"], r) for r in REFERENCES[2:])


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
    for root in ("/robot", "/world"):  # the y-flip that draws y up in rerun's y-down 2D view
        (flip,) = chunks_of(rrd, root, static=True)
        assert flip.column("Transform3D:scale").to_pylist() == [[[1.0, -1.0, 1.0]]]
    (ground,) = chunks_of(rrd, "/world/ground", static=True)
    (((x0, y0), (x1, y1)),) = ground.column("LineStrips2D:strips").to_pylist()[0]
    assert y0 == y1 == 0.0
    assert x0 < pts[..., 0].min() and x1 > pts[..., 0].max()


def test_series_equal_the_trajectory(rrd, traj, params):
    for entity, column in [("/angles/theta1", 2), ("/angles/theta2", 3), ("/rates/dtheta1", 6),
                           ("/rates/dtheta2", 7), ("/position/x", 0), ("/position/y", 1),
                           ("/velocity/dx", 4), ("/velocity/dy", 5)]:
        t, v = series(rrd, entity)
        np.testing.assert_allclose(t, traj.t, atol=1e-9)
        np.testing.assert_array_equal(v, traj.state[:, column], err_msg=entity)
    np.testing.assert_array_equal(series(rrd, "/control/u")[1], traj.u)
    # the COM series against the mass-weighted mean of the masses drawn in the robot view
    (batch,) = chunks_of(rrd, "/robot/masses")
    pts = np.array(batch.column("Points2D:positions").to_pylist())
    m = np.array([params.m1, params.m2, params.m3])
    com = np.einsum("k,nkd->nd", m, pts) / m.sum()
    np.testing.assert_allclose(series(rrd, "/position/com_x")[1], com[:, 0], atol=1e-5)
    np.testing.assert_allclose(series(rrd, "/position/com_y")[1], com[:, 1], atol=1e-5)


def test_forces_and_mode(rrd, traj, params):
    (fy,) = chunks_of(rrd, "/forces/Fy")
    np.testing.assert_allclose(np.concatenate(fy.column("Scalars:scalars").to_pylist()), traj.force[:, 1])
    (arrow,) = chunks_of(rrd, "/robot/contact_force")
    vec = np.array(arrow.column("Arrows2D:vectors").to_pylist())[:, 0]
    np.testing.assert_allclose(vec * params.total_mass * params.g, traj.force, rtol=1e-5, atol=1e-4)
    t, margin = series(rrd, "/forces/cone_margin")
    on_ground = np.array([m.value != "flight" for m in traj.mode])
    assert len(margin) == on_ground.sum()
    np.testing.assert_allclose(margin, params.mu_s * traj.force[on_ground, 1] - np.abs(traj.force[on_ground, 0]))
    (mode,) = chunks_of(rrd, "/mode")
    codes = np.concatenate(mode.column("Scalars:scalars").to_pylist())
    np.testing.assert_array_equal(codes, [MODE_CODES[m] for m in traj.mode])


def test_phases_change_at_the_events(rrd, traj):
    """The phase lanes switch exactly at the events that change the mode, and end with the run."""
    batches = chunks_of(rrd, "/phase")
    t = np.concatenate([sim_times(b) for b in batches])
    states = [s[0] for b in batches for s in b.column("StateChange:state").to_pylist()]
    order = np.argsort(t, kind="stable")
    t, states = t[order], [states[i] for i in order]
    assert states[-1] == "" and t[-1] == pytest.approx(traj.t[-1], abs=1e-9)
    assert states[0] == traj.mode[0].value and t[0] == pytest.approx(traj.t[0], abs=1e-9)
    switches = [(e.t, e.mode_after.value) for e in traj.events
                if e.mode_after is not None and e.mode_before is not None and e.mode_after != e.mode_before]
    assert switches, "the drop changes mode"
    got = list(zip(t[1:-1], states[1:-1]))
    assert len(got) == len(switches)
    for (tg, sg), (te, se) in zip(got, switches):
        assert sg == se and tg == pytest.approx(te, abs=1e-9)
    (labels,) = chunks_of(rrd, "/robot/phase")
    assert [x[0] for x in labels.column("Points2D:labels").to_pylist()] == [m.value for m in traj.mode]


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


def test_reference_series_are_dashed_and_complete(ref_rrd, ref_traj):
    paths = set(RrdReader(ref_rrd).store().schema().entity_paths())
    assert set(REFERENCES) <= paths
    ref, state = ref_traj.reference, ref_traj.state
    # the reference itself, NaN (a gap) where none; angles too, a turn away where the controller
    # said so (the regulator's reference is on the branch it acts on: no shift is drawn)
    for entity, i in zip(REFERENCES, (0, 1, 2, 3)):
        t, v = series(ref_rrd, entity)
        np.testing.assert_allclose(t, ref_traj.t, atol=1e-9)
        np.testing.assert_array_equal(v, ref[:, i])
    assert np.nanmax(np.abs(ref[:, 0] - state[:, 2])) > np.pi
    (batch,) = chunks_of(ref_rrd, "/angles/theta1_ref")
    alpha = np.array([c[0] for c in batch.column("SeriesLines:colors").to_pylist()]) & 0xFF
    assert set(np.unique(alpha)) == {0, 255}
    assert abs(np.mean(alpha == 255) - DASH_ON) < 0.1
    (style,) = chunks_of(ref_rrd, "/angles/theta1_ref", static=True)
    assert "SeriesLines:colors" not in style.schema.names  # a static colour would shadow the dashes
    (solid,) = chunks_of(ref_rrd, "/angles/theta1", static=True)
    assert "SeriesLines:colors" in solid.schema.names


def test_dash_colors():
    t = np.linspace(0.0, 1.0, 1001)
    c = dash_colors(t, (10, 20, 30), period=0.1)
    assert c.dtype == np.uint32
    np.testing.assert_array_equal(np.unique(c >> 8), [(10 << 16) | (20 << 8) | 30])
    on = (c & 0xFF) == 255
    assert on[0] and not on[np.searchsorted(t, 0.07)] and on[np.searchsorted(t, 0.105)]
    assert abs(on.mean() - DASH_ON) < 0.01


def test_mode_changes():
    t = np.arange(5.0)
    modes = [Mode.STANCE, Mode.STANCE, Mode.SLIDE, Mode.FLIGHT, Mode.FLIGHT]
    times, new = mode_changes(t, modes)
    np.testing.assert_array_equal(times, [0.0, 2.0, 3.0])
    assert new == [Mode.STANCE, Mode.SLIDE, Mode.FLIGHT]
    assert mode_changes(t, modes, previous=Mode.STANCE)[1] == [Mode.SLIDE, Mode.FLIGHT]


def _user_stream(path: Path) -> rr.RecordingStream:
    """A stream the caller owns, saving to ``path`` (no viewer, no port)."""
    rec = rr.RecordingStream("twolink", recording_id=uuid.uuid4(), make_default=False, make_thread_default=False)
    rec.save(path)
    return rec


def test_log_run_into_a_stream_the_user_owns(tmp_path, traj, params):
    rec = _user_stream(tmp_path / "mine.rrd")
    log_run(rec, traj, params, traj.events[:2], recording_name="mine")
    rec.disconnect()
    reader = RrdReader(tmp_path / "mine.rrd")
    assert len(reader.blueprints()) == 1  # sent by log_run
    assert set(blueprint_views(tmp_path / "mine.rrd")) == set(VIEWS)
    (batch,) = chunks_of(tmp_path / "mine.rrd", "/events")
    assert batch.num_rows == 2  # the events given, not the trajectory's
    np.testing.assert_array_equal(series(tmp_path / "mine.rrd", "/angles/theta1")[1], traj.state[:, 2])


def test_live_logging_in_parts_equals_the_whole_run(tmp_path, ref_traj, params, ref_rrd):
    """A run streamed piece by piece (as a live viewer gets it) reads back like the whole-run file."""
    rec = _user_stream(tmp_path / "live.rrd")
    live = RunLogger(rec, params, dash_period=0.05, recording_name="live")
    cuts = [0, 7, 40, 41, 70, len(ref_traj)]
    for a, b in zip(cuts[:-1], cuts[1:]):
        lo = ref_traj.t[a]
        hi = ref_traj.t[b] if b < len(ref_traj) else np.inf
        live.log(dataclasses.replace(
            ref_traj, t=ref_traj.t[a:b], state=ref_traj.state[a:b], mode=ref_traj.mode[a:b], u=ref_traj.u[a:b],
            force=ref_traj.force[a:b], reference=ref_traj.reference[a:b],
            events=[e for e in ref_traj.events if lo <= e.t < hi],
        ))
    live.finish()
    rec.disconnect()
    live_rrd = tmp_path / "live.rrd"
    for entity in SERIES + REFERENCES + ["/forces/cone_margin", "/control/u", "/mode"]:
        t_live, v_live = series(live_rrd, entity)
        t_whole, v_whole = series(ref_rrd, entity)
        if entity in REFERENCES:  # logged from the first part that has one (gaps where NaN after that)
            assert t_live[0] == ref_traj.t[7] and np.isnan(v_whole[:7]).all()
            t_whole, v_whole = t_whole[7:], v_whole[7:]
        np.testing.assert_allclose(t_live, t_whole, atol=1e-9, err_msg=entity)
        np.testing.assert_array_equal(v_live, v_whole, err_msg=entity)
    phases = [s[0] for b in chunks_of(live_rrd, "/phase") for s in b.column("StateChange:state").to_pylist()]
    whole = [s[0] for b in chunks_of(ref_rrd, "/phase") for s in b.column("StateChange:state").to_pylist()]
    assert phases == whole  # one lane per mode, not one per part
    events = [t for b in chunks_of(live_rrd, "/events") for t in sim_times(b)]
    np.testing.assert_allclose(sorted(events), [e.t for e in ref_traj.events], atol=1e-9)
    ground = last_static(live_rrd, "/world/ground")
    (((x0, _), (x1, _)),) = ground.column("LineStrips2D:strips").to_pylist()[0]
    r = positions(params, ref_traj.state.T)
    xs = np.concatenate([r.foot[0], r.joint[0], r.tip[0]])
    assert x0 < xs.min() and x1 > xs.max()  # the ground covers the whole run
    path = last_static(live_rrd, "/robot/com_path")  # the whole path so far, at each part
    assert len(path.column("LineStrips2D:strips").to_pylist()[0][0]) == len(ref_traj)


def test_bad_dash_period(params):
    rec = rr.RecordingStream("twolink", make_default=False, make_thread_default=False, default_enabled=False)
    with pytest.raises(ValueError, match="dash_period"):
        RunLogger(rec, params, dash_period=0.0)
