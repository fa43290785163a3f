"""The experiment runner: output directory contents, dataset consistency, atomic replacement,
determinism, overrides, the orbit-force analysis, sweeps and the ``twolink run`` exit codes."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from click.testing import CliRunner

from helpers import FORCES_SPEC, SWEEP_SPEC

from twolink.cli import main
from twolink.control.orbit_forces import FORCE_SAMPLES
from twolink.control.stance import orbit_ground_force
from twolink.control.zero_dynamics import make_orbit
from twolink.experiment import runner
from twolink.experiment.kinds import simulate as simulate_kind
from twolink.experiment.build import BuildError
from twolink.experiment.kinds.base import Progress
from twolink.experiment.loader import load_spec
from twolink.experiment.expectations import metric_value
from twolink.experiment.runner import OutputDirError, RunResult, run_experiment
from twolink.outputs import recording
from twolink.outputs.dataset import COLUMNS, REFERENCE_COLUMNS, read_json

DROP = """\
name: drop
description: passive drop
initial: {y: 0.3, theta1: 0.81, theta2: 1.02}
controller: {type: zero}
simulation: {t_final: 0.5}
expect:
  - {metric: t_end, max: 1.0}
"""

REGULATOR = """\
name: slide
initial: {equilibrium: true}
controller: {type: regulator, orbit: {amplitude: 0.15}}
simulation: {t_final: 1.5}
expect:
  - {metric: outcome, equals: slid}
  - {metric: slide_direction, equals: "+x"}
"""

FORCES, SWEEP = FORCES_SPEC, SWEEP_SPEC

FAST = {"outputs": {"recording": False, "report": False}}
ALL_FILES = {".twolink-run.json", "spec.yaml", "summary.json", "recording.rrd", "trajectory.parquet", "events.json", "report.md",
             "configuration.png", "frames.png", "forces_time.png"}


def write(tmp: Path, text: str, name: str = "spec.yaml", **sections: dict) -> Path:
    data = yaml.safe_load(text)
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    path = tmp / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run(tmp: Path, text: str, out: str = "out", overrides: tuple[str, ...] = (), **sections: dict) -> RunResult:
    path = write(tmp, text, **sections)
    return run_experiment(load_spec(path, overrides), tmp / out, quiet=True, spec_path=str(path),
                          overrides=overrides)


@pytest.fixture(scope="module")
def drop_run(tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    return run(tmp_path_factory.mktemp("drop"), DROP)


@pytest.fixture(scope="module")
def slide_run(tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    return run(tmp_path_factory.mktemp("slide"), REGULATOR)


# --------------------------------------------------------------------------- files


def test_run_directory_holds_every_file(drop_run: RunResult) -> None:
    files = {p.name for p in drop_run.out_dir.iterdir()}
    assert files == ALL_FILES
    siblings = [p.name for p in drop_run.out_dir.parent.iterdir()]
    assert not [s for s in siblings if ".tmp-" in s or ".old-" in s]
    report = (drop_run.out_dir / "report.md").read_text()
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report):
        assert (drop_run.out_dir / image).is_file(), image
        assert (drop_run.out_dir / image).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_outputs_switches(tmp_path: Path) -> None:
    result = run(tmp_path, DROP, outputs={"recording": False, "dataset": False, "report": False})
    assert {p.name for p in result.out_dir.iterdir()} == {".twolink-run.json", "spec.yaml", "summary.json"}


def test_parquet_columns_as_documented(drop_run: RunResult, slide_run: RunResult) -> None:
    assert pq.read_schema(drop_run.out_dir / "trajectory.parquet").names == list(COLUMNS)
    names = pq.read_schema(slide_run.out_dir / "trajectory.parquet").names
    assert names == [*COLUMNS, *REFERENCE_COLUMNS]


@pytest.mark.parametrize("which", ["drop_run", "slide_run"])
def test_events_match_mode_changes(which: str, request: pytest.FixtureRequest) -> None:
    result: RunResult = request.getfixturevalue(which)
    table = pq.read_table(result.out_dir / "trajectory.parquet")
    t = table.column("t").to_numpy()
    mode = table.column("mode").to_pylist()
    changes = [(float(t[i]), mode[i - 1], mode[i]) for i in range(1, len(mode)) if mode[i] != mode[i - 1]]
    events = read_json(result.out_dir / "events.json")
    switches = [(e["t"], e["mode_before"], e["mode_after"]) for e in events
                if e["mode_before"] and e["mode_after"] and e["mode_before"] != e["mode_after"]]
    assert len(changes) == len(switches) and changes
    for (tc, b1, a1), (te, b2, a2) in zip(changes, switches):
        assert tc == pytest.approx(te, abs=1e-12) and (b1, a1) == (b2, a2)


def test_summary_contents(drop_run: RunResult) -> None:
    s = read_json(drop_run.out_dir / "summary.json")
    assert s == drop_run.summary
    spec = load_spec(drop_run.out_dir / "spec.yaml")
    assert s["spec_hash"] == spec.spec_hash()
    assert s["outcome"] == drop_run.outcome == s["metrics"]["sim_outcome"]
    assert s["robot"] == spec.robot.to_parameters().as_dict()
    assert s["expectations"] == [{"metric": "t_end", "condition": "<= 1", "value": s["metrics"]["t_end"],
                                  "passed": True, "message": None}]
    prov = s["provenance"]
    assert set(prov["packages"]) == {"numpy", "scipy", "pydantic", "rerun-sdk", "matplotlib", "pyarrow"}
    assert all(prov["packages"].values())
    assert prov["wall_time_s"] > 0 and prov["timestamp_utc"].endswith("+00:00")
    assert prov["twolink"] and prov["python"]
    assert prov["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}", prov["git_commit"])


def test_regulator_metrics_and_outcome(slide_run: RunResult) -> None:
    m = slide_run.summary["metrics"]
    assert slide_run.outcome == "slid" and slide_run.passed
    assert m["slide_count"] >= 2 and m["slide_direction"] == "+x" and m["left_ground"] is False
    assert m["tracking_window_start"] == 0.75  # min(2 s, t_final / 2)
    assert m["orbit_period"] > 0 and m["slide_interval"] > 0


def test_metric_value_paths() -> None:
    metrics = {"plan": {"n": 1}, "orbits": [{"min_Fy": -3.0}], "x": 2}
    assert metric_value(metrics, "hopped", "outcome") == "hopped"
    assert metric_value(metrics, "o", "plan.n") == 1
    assert metric_value(metrics, "o", "orbits.0.min_Fy") == -3.0
    assert metric_value(metrics, "o", "orbits.5.min_Fy") is None
    assert metric_value(metrics, "o", "nope.n") is None


# --------------------------------------------------------------------------- atomic replacement


def test_interrupted_run_leaves_no_output(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate_kind, "simulate", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path, DROP)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.yaml"]


def test_interrupted_run_keeps_previous_output(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    first = run(tmp_path, DROP, outputs={"report": False})
    before = {p.name: p.read_bytes() for p in first.out_dir.iterdir()}

    def broken(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise KeyboardInterrupt

    monkeypatch.setattr(recording, "write_recording", broken)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path, DROP, overrides=("robot.m1=3",), outputs={"report": False})
    after = {p.name: p.read_bytes() for p in first.out_dir.iterdir()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "spec.yaml"]


def test_successful_rerun_replaces_previous(tmp_path: Path) -> None:
    run(tmp_path, DROP, outputs={"recording": False})
    assert (tmp_path / "out" / "report.md").is_file()  # the first run's, which the second does not write
    result = run(tmp_path, DROP, overrides=("robot.m1=3",), **FAST)
    assert not (result.out_dir / "report.md").exists() and not list(result.out_dir.glob("*.png"))
    assert read_json(result.out_dir / "summary.json")["robot"]["m1"] == 3.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "spec.yaml"]


def test_a_previous_run_someone_added_a_file_to_is_not_replaced(tmp_path: Path) -> None:
    """Only what twolink wrote is removed: a file added to a run directory, or one edited, keeps it there."""
    run(tmp_path, DROP, **FAST)
    before = {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir()}
    (tmp_path / "out" / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match=r"out: exists and holds notes\.txt, a file twolink did not write"):
        run(tmp_path, DROP, overrides=("robot.m1=3",), **FAST)
    (tmp_path / "out" / "notes.txt").unlink()
    (tmp_path / "out" / "events.json").write_text("[]")
    with pytest.raises(OutputDirError, match=r"out: exists and holds events\.json, changed since twolink wrote it"):
        run(tmp_path, DROP, overrides=("robot.m1=3",), **FAST)
    assert {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir()} == {**before, "events.json": b"[]"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "spec.yaml"]


def test_refuses_to_replace_a_foreign_directory(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "precious.txt").write_text("keep")
    with pytest.raises(OutputDirError):
        run(tmp_path, DROP, **FAST)
    assert (tmp_path / "out" / "precious.txt").read_text() == "keep"


# --------------------------------------------------------------------------- determinism, overrides


def test_same_spec_gives_identical_data(tmp_path: Path) -> None:
    a = run(tmp_path, DROP, out="a", outputs={"recording": False})
    b = run(tmp_path, DROP, out="b", outputs={"recording": False})
    ta, tb = (pq.read_table(r.out_dir / "trajectory.parquet") for r in (a, b))
    assert ta.equals(tb) and ta.schema.metadata == tb.schema.metadata
    for name in ("events.json", "spec.yaml", "report.md"):
        assert (a.out_dir / name).read_bytes() == (b.out_dir / name).read_bytes(), name
    strip = lambda s: {k: v for k, v in s.items() if k != "provenance"}  # noqa: E731
    assert strip(a.summary) == strip(b.summary)


def test_override_changes_spec_and_result(tmp_path: Path, drop_run: RunResult) -> None:
    result = run(tmp_path, DROP, overrides=("robot.m1=3",), **FAST)
    spec_yaml = yaml.safe_load((result.out_dir / "spec.yaml").read_text())
    assert spec_yaml["robot"]["m1"] == 3.0
    assert result.summary["overrides"] == ["robot.m1=3"]
    assert result.summary["spec_hash"] != drop_run.summary["spec_hash"]
    e_base, e_new = drop_run.summary["metrics"]["energy_initial"], result.summary["metrics"]["energy_initial"]
    assert e_new != pytest.approx(e_base)
    assert e_new - e_base == pytest.approx(1.0 * 9.8 * 0.3)  # one more kg at the foot, 0.3 m up


def test_build_error_writes_nothing(tmp_path: Path) -> None:
    with pytest.raises(BuildError) as info:
        run(tmp_path, REGULATOR, overrides=("controller.orbit.amplitude=0.7",))
    assert info.value.key == "controller.orbit.amplitude"
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- other kinds


def test_orbit_forces(tmp_path: Path) -> None:
    result = run(tmp_path, FORCES)
    files = {p.name for p in result.out_dir.iterdir()}
    assert files == {".twolink-run.json", "spec.yaml", "summary.json", "forces.parquet", "forces.png", "report.md"}
    table = pq.read_table(result.out_dir / "forces.parquet")
    assert table.column_names == ["amplitude", "t", "Fx", "Fy"]
    assert sorted(set(table.column("amplitude").to_pylist())) == [0.15, 0.35]
    m = result.summary["metrics"]
    small, large = m["orbits"]
    assert small["leaves_cone_sides"] == ["left"] and small["min_Fy"] > 0
    assert large["needs_negative_Fy"] and large["min_Fy"] < 0
    p = load_spec(result.out_dir / "spec.yaml").robot.to_parameters()
    phi = math.pi - 0.5

    def min_margin_and_fy(a: float) -> tuple[float, float]:
        _, F = orbit_ground_force(p, make_orbit(p, phi, a), FORCE_SAMPLES)
        return float(np.min(p.mu_s * F[:, 1] - np.abs(F[:, 0]))), float(np.min(F[:, 1]))

    for key, index in (("cone_exit_amplitude", 0), ("negative_fy_amplitude", 1)):
        a = m[key]
        assert 0.05 < a < 0.45
        assert min_margin_and_fy(a - 1e-4)[index] >= 0 > min_margin_and_fy(a + 1e-4)[index]
    assert m["cone_exit_amplitude"] < m["negative_fy_amplitude"]
    assert m["largest_valid_amplitude"] == pytest.approx(0.45)


def test_orbit_forces_scan_skips_invalid_amplitudes(tmp_path: Path) -> None:
    result = run(tmp_path, FORCES, analysis={"amplitudes": [0.15], "scan": {"min": 0.3, "max": 0.8, "steps": 6}},
                 outputs={"report": False})
    m = result.summary["metrics"]
    assert m["scan_valid"] < 6 and 0.3 <= m["largest_valid_amplitude"] < 0.8
    assert m["cone_exit_amplitude"] is not None and m["cone_exit_amplitude"] <= 0.3


def test_orbit_forces_impossible_amplitude_is_a_build_error(tmp_path: Path) -> None:
    with pytest.raises(BuildError) as info:
        run(tmp_path, FORCES, analysis={"amplitudes": [0.15, 0.9]})
    assert info.value.key == "analysis.amplitudes[1]"


def test_sweep(tmp_path: Path) -> None:
    result = run(tmp_path, SWEEP, outputs={"points": "full"})  # each point with its dataset and report
    out = result.out_dir
    assert result.outcome == "completed"
    assert {"sweep.json", "sweep.csv", "sweep.png", "report.md", "summary.json", "spec.yaml", "points"} <= {
        p.name for p in out.iterdir()}
    rows = read_json(out / "sweep.json")["rows"]
    assert [r["value"] for r in rows] == [2.0, 4.0]
    for r in rows:
        point = out / r["dir"]
        assert r["dir"].startswith("points/")
        assert {"summary.json", "trajectory.parquet", "events.json", "report.md"} <= {p.name for p in point.iterdir()}
        assert read_json(point / "summary.json")["robot"]["m1"] == r["value"]
        assert read_json(point / "summary.json")["outcome"] == r["outcome"]
    points = result.summary["metrics"]["points"]
    assert [p["outcome"] for p in points] == [r["outcome"] for r in rows]
    assert sum(result.summary["metrics"]["outcome_counts"].values()) == 2
    assert (out / "sweep.csv").read_text().splitlines()[0].startswith("index,value,outcome,")


# --------------------------------------------------------------------------- CLI


def cli(*args: object) -> object:
    return CliRunner().invoke(main, [str(a) for a in args])


def test_cli_run_exit_codes(tmp_path: Path) -> None:
    failing = DROP.replace("{metric: t_end, max: 1.0}", "{metric: max_foot_height, max: 0.1}")
    path = write(tmp_path, failing, **FAST)
    result = cli("run", path, "--out", tmp_path / "out")
    assert result.exit_code == 1, result.output
    assert "max_foot_height" in result.output and "FAILED" in result.output
    assert (tmp_path / "out" / "summary.json").is_file()
    result = cli("-q", "run", path, "expect=[]", "--out", tmp_path / "out")
    assert result.exit_code == 0 and result.output == ""


def test_cli_run_build_error(tmp_path: Path) -> None:
    path = write(tmp_path, REGULATOR)
    result = cli("run", path, "controller.orbit.amplitude=0.7", "--out", tmp_path / "out")
    assert result.exit_code == 2
    assert result.stderr.startswith(f"{path}: controller.orbit.amplitude: ")
    assert "Traceback" not in result.output and not (tmp_path / "out").exists()


def test_cli_run_interrupted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate_kind, "simulate", interrupted)
    result = cli("run", write(tmp_path, DROP), "--out", tmp_path / "out")
    assert result.exit_code == 130 and "interrupted" in result.stderr
    assert not (tmp_path / "out").exists()


def test_cli_run_refuses_foreign_directory(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x").write_text("")
    result = cli("run", write(tmp_path, DROP), "--out", tmp_path / "out")
    assert result.exit_code == 2 and "refusing" in result.stderr


def test_cli_run_prints_summary_and_events(tmp_path: Path) -> None:
    result = cli("-v", "run", write(tmp_path, DROP, **FAST), "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    summary = read_json(tmp_path / "out" / "summary.json")
    assert result.output.startswith(f"drop: {summary['outcome']}")
    assert "events:" in result.output and "touchdown" in result.output
    assert f"output: {tmp_path / 'out'}" in result.output


def test_progress_line_only_when_enabled(capsys: pytest.CaptureFixture[str]) -> None:
    shown = Progress("drop", 0.5, enabled=True, interval=0.0)
    shown(0.25)
    shown(0.1)  # solver trial steps go back and forth: the display never goes backwards
    shown.close()
    err = capsys.readouterr().err
    assert err.startswith("\rdrop: t = 0.250 / 0.5 s\rdrop: t = 0.250 / 0.5 s") and err.endswith("\r")
    hidden = Progress("drop", 0.5, enabled=False)
    hidden(0.25)
    hidden.close()
    assert capsys.readouterr().err == ""


def test_no_progress_when_stderr_is_not_a_tty(tmp_path: Path) -> None:
    result = cli("run", write(tmp_path, DROP, **FAST), "--out", tmp_path / "out")
    assert result.exit_code == 0 and result.stderr == ""
