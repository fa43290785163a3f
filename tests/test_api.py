"""The Python API (`twolink.load_spec`, `twolink.run`, `twolink.open_run`, `twolink.Result`):
its doctests, its docstrings, a light ``import twolink``, the same run directory as ``twolink
run``, a saved run read back unchanged, nothing written without ``out``, streaming into a Rerun
recording while the run goes, and the README's "From Python" example."""

from __future__ import annotations

import doctest
import inspect
import re
import subprocess
import sys
import tempfile
import uuid
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

import twolink
from helpers import FORCES_SPEC, SWEEP_SPEC
from twolink.cli import main
from twolink.experiment.build import build
from twolink.experiment.loader import SpecError
from twolink.sim.hybrid import simulate

REPO = Path(__file__).resolve().parents[1]

DROP = """\
name: drop
initial: {y: 0.3, theta1: 0.81, theta2: 1.02}
controller: {type: zero}
simulation: {t_final: 0.6}
expect:
  - {metric: t_end, max: 1.0}
"""
OVERRIDES = ("simulation.t_final=0.5",)


@pytest.fixture(scope="module")
def drop_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "drop.yaml"
    path.write_text(DROP)
    return path


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory, drop_file: Path) -> twolink.Result:
    """The drop run through the API, writing its run directory."""
    return twolink.run(str(drop_file), OVERRIDES, out=tmp_path_factory.mktemp("api") / "drop")


def strip_provenance(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "provenance"}


# --------------------------------------------------------------------------- documentation


def test_doctests_run(monkeypatch: pytest.MonkeyPatch) -> None:
    from twolink import api

    monkeypatch.chdir(REPO)  # the examples name experiments/*.yaml
    for module, least in ((api, 15), (twolink, 1)):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, report=False)
        assert result.failed == 0, f"{module.__name__}: {result.failed} doctest(s) failed"
        assert result.attempted >= least, module.__name__
    docs = doctest.testfile(str(REPO / "docs" / "api.md"), module_relative=False, optionflags=doctest.ELLIPSIS,
                            report=False)
    assert docs.failed == 0 and docs.attempted >= 8, docs


def undocumented(namespace: object, names: list[str]) -> list[str]:
    """Public functions and classes among ``names`` (and public members of those classes) without a docstring."""
    missing = []
    for name in names:
        obj = getattr(namespace, name)
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        if not inspect.getdoc(obj) or obj.__doc__ is None:
            missing.append(name)
        if inspect.isclass(obj) and obj.__module__.startswith("twolink.api"):
            for member, value in vars(obj).items():
                if member.startswith("_"):
                    continue
                target = value.fget if isinstance(value, property) else getattr(value, "func", value)
                if callable(target) and not (getattr(target, "__doc__", None) or "").strip():
                    missing.append(f"{name}.{member}")
    return missing


def test_every_public_name_has_a_docstring() -> None:
    assert set(twolink.__all__) >= {"load_spec", "run", "open_run", "Result", "SpecError"}
    assert undocumented(twolink, list(twolink.__all__)) == []
    from twolink import api

    assert undocumented(api, list(api.__all__)) == []


def test_docstring_check_catches_a_missing_docstring() -> None:
    class Bare:
        def method(self) -> None:
            pass

    Bare.__module__ = "twolink.api"
    namespace = type("ns", (), {"f": staticmethod(lambda: None), "Bare": Bare})
    assert undocumented(namespace, ["f", "Bare"]) == ["f", "Bare", "Bare.method"]


LOADED_PROBE = """\
import sys
import twolink
assert "twolink.api" not in sys.modules and twolink.__version__
from twolink.cli import main
try:
    main({args!r})
except SystemExit as stop:
    assert stop.code == 0, stop.code
heavy = {{"matplotlib", "pyarrow", "rerun", "pandas"}}
print("LOADED", *sorted(m for m in sys.modules if m.split(".")[0] in heavy or m == "twolink.sim.hybrid"))
"""


def modules_loaded_by(args: list[str]) -> list[str]:
    """The heavy libraries (and the simulator) in ``sys.modules`` after ``twolink ARGS`` in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", LOADED_PROBE.format(args=args)], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().splitlines()[-1].split()
    assert last[0] == "LOADED", out.stdout
    return last[1:]


def test_import_twolink_help_and_validate_stay_light() -> None:
    assert modules_loaded_by(["--help"]) == []
    # 'twolink validate' builds each spec, and build.py takes SimulationOptions from twolink.sim.hybrid
    assert modules_loaded_by(["validate", "experiments/"]) in ([], ["twolink.sim.hybrid"])
    assert modules_loaded_by(["run", "--help"]) == []


# --------------------------------------------------------------------------- load_spec


def test_load_spec_from_path_mapping_and_text(drop_file: Path) -> None:
    from_path = twolink.load_spec(drop_file, OVERRIDES)
    from_mapping = twolink.load_spec(yaml.safe_load(DROP), OVERRIDES)
    from_text = twolink.load_spec(DROP, list(OVERRIDES))
    assert from_path.simulation.t_final == 0.5
    assert from_path.spec_hash() == from_mapping.spec_hash() == from_text.spec_hash()


def test_spec_errors_are_the_cli_lines(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(DROP.replace("controller: {type: zero}", "controller: {type: zero, gain: 1}"))
    impossible = tmp_path / "impossible.yaml"  # valid, but cannot be built: a check of 'twolink validate'
    impossible.write_text(DROP.replace("- {metric: t_end, max: 1.0}", "- {metric: advance, max: 1.0}"))
    for path in (bad, impossible, tmp_path / "missing.yaml"):
        with pytest.raises(SpecError) as caught:
            twolink.load_spec(str(path))
        cli = CliRunner().invoke(main, ["validate", str(path)])
        assert cli.exit_code == 2
        assert str(caught.value).splitlines() == cli.stderr.splitlines(), path.name
        assert len(str(caught.value).splitlines()) == 1
    with pytest.raises(SpecError, match=r"^<spec>: robot.m1: must be > 0"):
        twolink.run({**yaml.safe_load(DROP), "robot": {"m1": 0}})
    with pytest.raises(TypeError):
        twolink.load_spec(42)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- run directories


def test_api_and_cli_write_identical_run_directories(tmp_path: Path, drop_file: Path,
                                                      saved: twolink.Result) -> None:
    cli_dir = tmp_path / "cli"
    result = CliRunner().invoke(main, ["-q", "run", str(drop_file), *OVERRIDES, "--out", str(cli_dir)])
    assert result.exit_code == 0, result.output
    api_dir = saved.out_dir
    files = sorted(p.name for p in api_dir.iterdir())
    assert files == sorted(p.name for p in cli_dir.iterdir())
    assert {"spec.yaml", "summary.json", "trajectory.parquet", "events.json", "recording.rrd", "report.md",
            "configuration.png"} <= set(files)
    import json

    for name in files:
        a, b = (d / name for d in (api_dir, cli_dir))
        if name == "summary.json":
            sa, sb = (json.loads(p.read_text()) for p in (a, b))
            assert strip_provenance(sa) == strip_provenance(sb)
            assert sa["spec_path"] == str(drop_file) and sa["overrides"] == list(OVERRIDES)
        elif name == "recording.rrd":  # each recording has its own random id and start time: compare the data
            assert rrd_content(a) == rrd_content(b)
        elif name == ".twolink-run.json":  # each run its own run id: the same files, the same bytes
            ra, rb = (json.loads(p.read_text())["files"] for p in (a, b))
            assert sorted(ra) == sorted(rb) == sorted(f for f in files if f != name)
            assert {f: h for f, h in ra.items() if f not in ("summary.json", "recording.rrd")} == {
                f: h for f, h in rb.items() if f not in ("summary.json", "recording.rrd")}
        else:
            assert a.read_bytes() == b.read_bytes(), name


def rrd_content(path: Path) -> list:
    """Each chunk of the ``.rrd`` (entity, static, columns) without its row ids and the recording's start time."""
    from rerun.chunk import RrdReader

    content = []
    for chunk in RrdReader(path).store().stream():
        batch = chunk.to_record_batch()
        columns = {n: batch.column(n).to_pylist() for n in batch.schema.names
                   if n not in ("rerun.controls.RowId", "RecordingInfo:start_time")}
        content.append((chunk.entity_path, chunk.is_static, columns))
    return content


def test_rrd_content_sees_a_different_run(tmp_path: Path, drop_file: Path, saved: twolink.Result) -> None:
    other = twolink.run(str(drop_file), [*OVERRIDES, "robot.m3=1.1"], out=tmp_path / "other")
    a, b = rrd_content(saved.out_dir / "recording.rrd"), rrd_content(other.out_dir / "recording.rrd")
    assert len(a) > 20 and a != b


def test_open_run_gives_back_the_run(saved: twolink.Result) -> None:
    back = twolink.open_run(saved.out_dir)
    assert back.trajectory.equals(saved.trajectory)
    assert back.trajectory.schema.metadata == saved.trajectory.schema.metadata
    assert back.events == saved.events and len(back.events) >= 3
    assert back.metrics == saved.metrics and back.summary == saved.summary
    assert back.spec_dict == saved.spec_dict and back.spec.spec_hash() == saved.summary["spec_hash"]
    assert (back.outcome, back.message, back.out_dir) == (saved.outcome, saved.message, saved.out_dir)
    # and what it reads is what the simulator computed
    traj = simulate(*_setup(saved.spec))
    np.testing.assert_array_equal(back.trajectory["t"].to_numpy(), traj.t)
    np.testing.assert_array_equal(back.trajectory["theta1"].to_numpy(), traj.state[:, 2])
    assert [e["kind"] for e in back.events] == [e.kind for e in traj.events]


def _setup(spec):  # noqa: ANN001, ANN202
    s = build(spec)
    return s.params, s.controller, s.initial_state, s.options


def test_in_memory_run_equals_the_saved_one(saved: twolink.Result, drop_file: Path) -> None:
    memory = twolink.run(str(drop_file), OVERRIDES)
    assert memory.out_dir is None
    assert memory.trajectory.equals(saved.trajectory)
    assert memory.events == saved.events
    assert strip_provenance(memory.summary) == strip_provenance(saved.summary)
    assert memory.passed and memory.failures == []


def test_open_run_errors(tmp_path: Path, saved: twolink.Result) -> None:
    with pytest.raises(twolink.RunDirError, match="no such run directory"):
        twolink.open_run(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(twolink.RunDirError, match=r"summary.json: missing \(not a twolink run directory\)"):
        twolink.open_run(tmp_path / "empty")
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(saved.out_dir, broken)
    (broken / "trajectory.parquet").write_bytes(b"not parquet")
    with pytest.raises(twolink.RunDirError, match="trajectory.parquet: cannot be read"):
        twolink.open_run(broken)


def test_out_none_writes_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cwd, temp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    temp.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    spec = yaml.safe_load(DROP)
    result = twolink.run(spec)  # outputs.recording, dataset and report are all on: none is written
    assert result.trajectory.num_rows > 10
    sweep = twolink.run(SWEEP_SPEC)  # a kind made of child runs works in a temporary directory
    assert sweep.out_dir is None and sweep.metrics["outcome_counts"]
    assert list(cwd.iterdir()) == [] and list(temp.iterdir()) == []
    assert result.figures and list(temp.iterdir()) == []


def test_other_kinds_have_outcome_and_metrics_but_no_trajectory(tmp_path: Path) -> None:
    forces = twolink.run(FORCES_SPEC, out=tmp_path / "forces")
    assert forces.kind == "orbit_forces" and forces.outcome == "completed"
    assert forces.metrics == twolink.open_run(tmp_path / "forces").metrics
    assert forces.trajectory is None
    with pytest.raises(ValueError, match="a run of kind orbit_forces has no trajectory"):
        forces.to_pandas()
    with pytest.raises(ValueError, match="no trajectory"):
        forces.log_to_rerun(None)  # type: ignore[arg-type]
    (fig,) = forces.figures.values()  # the saved Figure 4 in a matplotlib Figure
    assert list(forces.figures) == ["forces"] and "cone" in fig.get_label().lower()


def test_run_saved_without_its_dataset(tmp_path: Path) -> None:
    spec = {**yaml.safe_load(DROP), "outputs": {"dataset": False, "recording": False, "report": False}}
    ran = twolink.run(spec, out=tmp_path / "run")
    assert ran.trajectory is not None  # the run itself has it
    back = twolink.open_run(tmp_path / "run")
    assert back.metrics == ran.metrics and back.trajectory is None and back.events == []
    with pytest.raises(ValueError, match="outputs.dataset: false"):
        back.to_pandas()


def test_figures_are_drawn_from_the_trajectory(saved: twolink.Result) -> None:
    from matplotlib.figure import Figure

    figures = saved.figures
    assert list(figures) == ["configuration", "frames", "forces_time"]
    assert all(isinstance(f, Figure) for f in figures.values())
    (theta1,) = [line for line in figures["configuration"].axes[0].get_lines() if line.get_label() == "simulated"]
    np.testing.assert_array_equal(theta1.get_xdata(), saved.trajectory["t"].to_numpy())
    np.testing.assert_array_equal(theta1.get_ydata(), saved.trajectory["theta1"].to_numpy())
    assert figures["configuration"].get_label().startswith("θ1, θ2 and foot x")
    assert saved.figures is figures  # drawn once


def test_to_pandas(saved: twolink.Result) -> None:
    df = saved.to_pandas()
    assert list(df.columns) == saved.trajectory.column_names
    np.testing.assert_array_equal(df["theta1"].to_numpy(), saved.trajectory["theta1"].to_numpy())


# --------------------------------------------------------------------------- Rerun


def _file_stream(path: Path):  # noqa: ANN202
    import rerun as rr

    rec = rr.RecordingStream("twolink-test", recording_id=uuid.uuid4(), make_default=False,
                             make_thread_default=False)
    rec.save(path)
    return rec


def _series(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    from test_outputs_recording import series

    return series(path, entity)


def test_log_to_rerun(tmp_path: Path, saved: twolink.Result) -> None:
    rec = _file_stream(tmp_path / "mine.rrd")
    saved.log_to_rerun(rec)
    rec.disconnect()
    t, theta1 = _series(tmp_path / "mine.rrd", "/angles/theta1")
    np.testing.assert_allclose(t, saved.trajectory["t"].to_numpy(), atol=1e-9)
    np.testing.assert_array_equal(theta1, saved.trajectory["theta1"].to_numpy())


def test_simulator_hands_out_the_run_piece_by_piece(saved: twolink.Result) -> None:
    pieces = []
    traj = simulate(*_setup(saved.spec), on_segment=pieces.append)
    assert len(pieces) >= 3  # the drop touches down and changes mode: several phases
    assert all(p.outcome == "running" for p in pieces[:-1]) and pieces[-1].outcome == traj.outcome
    np.testing.assert_array_equal(np.concatenate([p.t for p in pieces]), traj.t)
    np.testing.assert_array_equal(np.concatenate([p.state for p in pieces]), traj.state)
    np.testing.assert_array_equal(np.concatenate([p.u for p in pieces]), traj.u)
    assert [m for p in pieces for m in p.mode] == traj.mode
    assert [e.kind for p in pieces for e in p.events] == [e.kind for e in traj.events]
    np.testing.assert_array_equal(traj.t, simulate(*_setup(saved.spec)).t)


def test_run_streams_into_a_recording(tmp_path: Path, drop_file: Path, saved: twolink.Result,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from twolink.outputs import recording

    logged = []
    original = recording.RunLogger.log
    monkeypatch.setattr(recording.RunLogger, "log", lambda self, part: (logged.append(len(part.t)),
                                                                          original(self, part)))
    rec = _file_stream(tmp_path / "live.rrd")
    result = twolink.run(str(drop_file), OVERRIDES, recording=rec)
    rec.disconnect()
    assert len(logged) >= 3 and sum(logged) == result.trajectory.num_rows  # piece by piece, as it went
    t, theta1 = _series(tmp_path / "live.rrd", "/angles/theta1")
    np.testing.assert_allclose(t, saved.trajectory["t"].to_numpy(), atol=1e-9)
    np.testing.assert_array_equal(theta1, saved.trajectory["theta1"].to_numpy())


def test_cli_spawn_streams_and_no_viewer_without_it(tmp_path: Path, drop_file: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    import rerun as rr

    from twolink import cli

    def no_viewer(*args: object, **kwargs: object) -> None:
        raise AssertionError("a viewer was spawned or connected")

    for name in ("spawn", "connect_grpc", "serve_grpc"):
        monkeypatch.setattr(rr.RecordingStream, name, no_viewer)
    monkeypatch.setattr(rr, "spawn", no_viewer)
    plain = CliRunner().invoke(main, ["-q", "run", str(drop_file), *OVERRIDES, "--out", str(tmp_path / "a")])
    assert plain.exit_code == 0, plain.output

    live, streams = tmp_path / "live.rrd", []
    monkeypatch.setattr(cli, "_spawned_recording", lambda: streams.append(_file_stream(live)) or streams[0])
    spawned = CliRunner().invoke(main, ["-q", "run", str(drop_file), *OVERRIDES, "--spawn",
                                        "--out", str(tmp_path / "b")])
    assert spawned.exit_code == 0, spawned.output
    streams[0].disconnect()  # a file instead of a viewer: closed to be read
    t, _ = _series(live, "/angles/theta1")
    assert len(t) == twolink.open_run(tmp_path / "b").trajectory.num_rows


# --------------------------------------------------------------------------- README


def test_readme_from_python_example_runs_as_printed(monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("## From Python", 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    monkeypatch.chdir(REPO)
    plt.close("all")
    namespace: dict = {"__name__": "__readme__"}
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*non-interactive")  # plt.show() on the Agg backend
        exec(compile(code, "README.md", "exec"), namespace)
    hop = namespace["result"]
    assert hop.outcome == "hopped" and hop.out_dir is None and 0.2 < hop.metrics["advance"] < 0.5
    assert capsys.readouterr().out == f"hopped: the foot advanced {hop.metrics['advance']:.3f} m\n"
    (line,) = plt.gcf().axes[0].get_lines()
    np.testing.assert_array_equal(line.get_xdata(), hop.trajectory["t"].to_numpy())
    np.testing.assert_array_equal(line.get_ydata(), hop.trajectory["theta1"].to_numpy())
    plt.close("all")
