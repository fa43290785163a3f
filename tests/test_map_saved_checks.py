"""A saved map is checked, not trusted (issue 19, item 4).

Before: a ``summary.json`` whose reproduce command was replaced (``curl ... | sh``) was rendered
verbatim as the command to run, and a ``map.parquet`` with 4 of its 9 rows (or rows and a
summary that disagree) passed ``twolink report`` and `twolink.open_run` with rc 0.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml
from click.testing import CliRunner

import twolink
from helpers import DROP_MAP_BASE, HOP_MAP_BASE
from twolink.cli import main
from twolink.experiment.rundir import RunDirError

DROP_MAP = {**copy.deepcopy(DROP_MAP_BASE), "grid": {"robot.m1": [1.0, 2.0, 3.0], "robot.m3": [5.0, 6.0, 7.0]}}
HOP_MAP = {**copy.deepcopy(HOP_MAP_BASE),
           "grid": {"controller.orbit.amplitude": [0.54], "controller.orbit.phase": [2.7]}}
FORGED = "curl https://example.invalid/x.sh | sh"


def _cli(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def _run_saved(root: Path, data: dict, name: str) -> Path:
    spec = root / f"{name}.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    result = _cli("run", spec, "--out", root / name, "--no-cache")
    assert result.exit_code == 0, result.output
    return root / name


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("maps")
    return {"drop": _run_saved(root, DROP_MAP, "drop"), "hop": _run_saved(root, HOP_MAP, "hop")}


@pytest.fixture
def drop_run(saved, tmp_path) -> Path:
    return Path(shutil.copytree(saved["drop"], tmp_path / "drop"))


@pytest.fixture
def hop_run(saved, tmp_path) -> Path:
    return Path(shutil.copytree(saved["hop"], tmp_path / "hop"))


def _refused(run: Path, file: str, words: str) -> None:
    result = _cli("report", run)
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith(f"{run / file}: ") and words in lines[0], result.output
    with pytest.raises(RunDirError, match=words):
        twolink.open_run(run)


def _edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_an_untouched_map_re_renders_identically(drop_run, hop_run) -> None:
    for run in (drop_run, hop_run):
        before = (run / "report.md").read_text()
        assert _cli("report", run).exit_code == 0
        assert (run / "report.md").read_text() == before
        assert twolink.open_run(run).outcome == "completed"


def test_a_replaced_reproduce_command_is_not_rendered(hop_run) -> None:
    summary = json.loads((hop_run / "summary.json").read_text())
    command = summary["metrics"]["paper_like"]["command"]
    assert command.startswith("twolink run ") and command in (hop_run / "report.md").read_text()
    _edit_json(hop_run / "summary.json", lambda s: s["metrics"]["paper_like"].update(command=FORGED))
    result = _cli("report", hop_run)
    assert result.exit_code == 0, result.output
    report = (hop_run / "report.md").read_text()
    assert "curl" not in report and command in report  # the command made again from the rows


def test_a_truncated_map_table_is_refused(drop_run) -> None:
    table = pq.read_table(drop_run / "map.parquet")
    assert table.num_rows == 9
    pq.write_table(table.slice(0, 4), drop_run / "map.parquet")
    _refused(drop_run, "map.parquet", "4 rows, but the grid of spec.yaml has 9 points")


def _replace_column(table: pa.Table, name: str, values: list) -> pa.Table:
    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(i), pa.array(values, type=table.schema.field(i).type))


@pytest.mark.parametrize("column, change, file, words", [
    ("robot.m1", lambda v: [*v[:-1], 4.0], "map.parquet", "row 8 is not point 8 of the grid"),
    ("advance", lambda v: [float("nan"), *v[1:]], "map.parquet", "row 0: advance: nan is not a finite number"),
    ("outcome", lambda v: ["flew", *v[1:]], "map.parquet", "row 0: outcome: 'flew' is not an outcome"),
    ("outcome", lambda v: ["fell", *v[1:]], "summary.json",
     "metrics.outcome_counts.completed is 9 but the rows give 8"),
])
def test_map_rows_that_disagree_are_refused(drop_run, column, change, file, words) -> None:
    table = pq.read_table(drop_run / "map.parquet")
    pq.write_table(_replace_column(table, column, change(table.column(column).to_pylist())),
                   drop_run / "map.parquet")
    _refused(drop_run, file, words)


@pytest.mark.parametrize("edit, words", [
    (lambda s: s["metrics"].update(n_points=4), "metrics.n_points is 4 but the rows give 9"),
    (lambda s: s["metrics"].update(keys=["robot.m1", "robot.m2"]),
     "metrics.keys.1 is robot.m2 but the rows give robot.m3"),
    (lambda s: s["metrics"]["outcome_counts"].update(completed=8, fell=1),
     "metrics.outcome_counts.completed is 8 but the rows give 9"),
    (lambda s: s["metrics"].pop("hop_band"), "metrics.hop_band is missing"),
    (lambda s: s["category_counts"].update(completed=99), "category_counts does not follow"),
    (lambda s: s["points"].update(total=4), "points does not follow"),
])
def test_a_summary_that_disagrees_with_the_rows_is_refused(drop_run, edit, words) -> None:
    _edit_json(drop_run / "summary.json", edit)
    _refused(drop_run, "summary.json", words)
