"""One loader for a saved run directory (`twolink.experiment.runner.load_run`): `twolink.open_run`
and ``twolink report`` refuse the same damage with the same one line naming the file and key.

Before it, `open_run` accepted a ``summary.robot`` that disagreed with ``spec.yaml`` (or was not
a mapping of the robot's parameters) and `Result.figures` then raised a raw numpy error; a
``trajectory.parquet`` without a column or an ``events.json`` of bad records gave a message
that named no file.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import twolink
from helpers import DROP_SPEC
from twolink.cli import main


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("loader") / "drop"
    twolink.run(DROP_SPEC, out=out)
    return out


def _summary(edit: Callable[[dict], None]) -> Callable[[Path], None]:
    def apply(run_dir: Path) -> None:
        path = run_dir / "summary.json"
        summary = json.loads(path.read_text())
        edit(summary)
        path.write_text(json.dumps(summary))
    return apply


def _table(edit: Callable[[pa.Table], pa.Table]) -> Callable[[Path], None]:
    def apply(run_dir: Path) -> None:
        path = run_dir / "trajectory.parquet"
        pq.write_table(edit(pq.read_table(path)), path)
    return apply


def _events(records: object) -> Callable[[Path], None]:
    return lambda run_dir: (run_dir / "events.json").write_text(json.dumps(records))


def _modes(table: pa.Table) -> pa.Table:
    i = table.column_names.index("mode")
    return table.set_column(i, "mode", pa.array(["hover"] * table.num_rows))


DAMAGE = {
    "robot value": (_summary(lambda s: s["robot"].update(m1="heavy")),
                    "summary.json: robot.m1 is heavy but spec.yaml gives 2"),
    "robot negative": (_summary(lambda s: s["robot"].update(m1=-1)), "summary.json: robot.m1 is -1 but spec.yaml gives 2"),
    "robot not a mapping": (_summary(lambda s: s.update(robot=[2, 7, 7])), "summary.json: robot: not a JSON object"),
    "robot extra key": (_summary(lambda s: s["robot"].update(m4=1.0)), "summary.json: robot.m4: not a robot parameter"),
    "robot key missing": (_summary(lambda s: s["robot"].pop("l2")), "summary.json: robot.l2: missing"),
    "metrics": (_summary(lambda s: s.update(metrics=[1])), "summary.json: metrics: not a JSON object"),
    "overrides": (_summary(lambda s: s.update(overrides=["robot.m1=3"])), "summary.json: expectations_enforced"),
    "summary not an object": (lambda d: (d / "summary.json").write_text("[1, 2]"), "summary.json: not a JSON object"),
    "summary not JSON": (lambda d: (d / "summary.json").write_text("{"), "summary.json: cannot be read"),
    "dataset missing": (lambda d: (d / "trajectory.parquet").unlink(), "trajectory.parquet: missing"),
    "dataset not parquet": (lambda d: (d / "trajectory.parquet").write_bytes(b"PAR1"), "trajectory.parquet: cannot be read"),
    "dataset column missing": (_table(lambda t: t.drop(["theta1"])), "trajectory.parquet: cannot be read: ValueError: column theta1: missing"),
    "dataset column type": (_table(lambda t: t.set_column(t.column_names.index("u"), "u", pa.array(["0"] * t.num_rows))),
                            "trajectory.parquet: cannot be read: ValueError: column u: string, not double"),
    "dataset mode": (_table(_modes), "column mode: 'hover' is not a contact mode"),
    "events missing": (lambda d: (d / "events.json").unlink(), "events.json: missing"),
    "events not a list": (_events({"t": 0}), "events.json: cannot be read: ValueError: not a JSON list of event records"),
    "events record": (_events([1, 2]), "events.json: cannot be read: ValueError: [0]: not an event record"),
    "events state": (_events([{"t": 0.0, "kind": "start", "state": [0.0] * 7}]), "events.json: cannot be read: ValueError: [0].state"),
    "events time": (_events([{"kind": "start", "state": [0.0] * 8}]), "events.json: cannot be read: ValueError: [0].t: missing"),
    "events mode": (_events([{"t": 0.0, "kind": "start", "mode_after": "hover", "state": [0.0] * 8}]),
                    "[0].mode_after: 'hover' is not a contact mode"),
}


@pytest.fixture(params=list(DAMAGE), ids=list(DAMAGE))
def damaged(request: pytest.FixtureRequest, saved: Path, tmp_path: Path) -> tuple[Path, str]:
    damage, words = DAMAGE[request.param]
    run_dir = Path(shutil.copytree(saved, tmp_path / "run"))
    damage(run_dir)
    return run_dir, words


def test_open_run_refuses_it_naming_the_file_and_key(damaged: tuple[Path, str]) -> None:
    run_dir, words = damaged
    with pytest.raises(twolink.RunDirError) as info:
        twolink.open_run(run_dir)
    assert words in str(info.value) and str(run_dir) in str(info.value)
    assert "\n" not in str(info.value)


def test_twolink_report_refuses_it_the_same_way(damaged: tuple[Path, str]) -> None:
    run_dir, words = damaged
    with pytest.raises(twolink.RunDirError) as info:
        twolink.open_run(run_dir)
    result = CliRunner().invoke(main, ["report", str(run_dir)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert result.output.strip() == str(info.value)


def test_an_undamaged_copy_opens_and_draws(saved: Path, tmp_path: Path) -> None:
    """The checks refuse damage, not the run: a copy opens, draws its figures and re-renders."""
    run_dir = Path(shutil.copytree(saved, tmp_path / "run"))
    result = twolink.open_run(run_dir)
    assert sorted(result.figures) == ["configuration", "forces_time", "frames"]
    assert result.params.m1 == 2.0 and [e["kind"] for e in result.events] == ["start", "touchdown"]
    assert CliRunner().invoke(main, ["report", str(run_dir)]).exit_code == 0


def test_a_run_without_its_dataset_opens_but_does_not_re_render(tmp_path: Path) -> None:
    """``outputs.dataset: false``: open_run gives outcome and metrics; there is nothing to draw from."""
    spec = DROP_SPEC.replace("outputs: {recording: false}", "outputs: {recording: false, dataset: false}")
    ran = twolink.run(spec, out=tmp_path / "run")
    back = twolink.open_run(tmp_path / "run")
    assert back.metrics == ran.metrics and back.trajectory is None and back.figures == {}
    result = CliRunner().invoke(main, ["report", str(tmp_path / "run")])
    assert result.exit_code == 2 and "events.json: missing (deleted, or the run had outputs.dataset: false)" in result.output
