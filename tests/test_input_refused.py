"""Bad input that used to get through validation (issue 19, items 9-13), now refused up front.

Each case goes through the command line (``validate`` and ``run``: exit 2, one line naming
the file and the key, no traceback, nothing written) or, for the overrides of the Python API,
through `twolink.run` / `twolink.load_spec`.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

import twolink
from twolink.cli import main
from twolink.experiment.grid import load_map_spec, reproduce_command, expand_grid
from twolink.experiment.loader import SpecError, normalize_overrides, validate_mapping
from twolink.experiment.rundir import NAME_MAX
from twolink.experiment.spec import MAX_NAME_LENGTH
from helpers import DROP_MAP_BASE, DROP_SPEC, QUICK_DROP_SPEC, SWEEP_SPEC


DROP_FILE = Path(__file__).resolve().parents[1] / "experiments" / "drop.yaml"


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_line(result, expected: str, code: int = 2) -> None:
    """Exit ``code`` with exactly one stderr line, equal to ``expected``, and no traceback."""
    assert result.exit_code == code, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert result.stderr.splitlines() == [expected]
    assert "Traceback" not in result.output


def refused(tmp_path: Path, spec: Path, expected: str, *overrides: str) -> None:
    """``validate`` (without overrides) and ``run`` both give exit 2 and the one line; ``run`` writes nothing."""
    if not overrides:
        one_line(invoke("validate", spec), expected)
    out = tmp_path / "out"
    one_line(invoke("run", spec, *overrides, "--out", out, "-q"), expected)
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith("out.")]


def write_map(tmp_path: Path, grid_yaml: str, file: str = "map.yaml", **base) -> Path:
    data = copy.deepcopy(DROP_MAP_BASE)
    data["outputs"] = {"recording": False, "report": False}
    data.update(base)
    path = tmp_path / file
    path.write_text(yaml.safe_dump(data, sort_keys=False) + "grid:\n" + grid_yaml, encoding="utf-8")
    return path


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TWOLINK_CACHE_DIR", str(tmp_path / "cache"))


# --------------------------------------------------------------------------- 9: one axis, two spellings


@pytest.mark.parametrize("grid, expected", [
    ("  robot.m1: [1.0, 2.0]\n  robot:\n    m1: [3.0]\n  robot.m2: [1.0, 2.0]\n",
     "grid.robot.m1: given twice, as 'robot.m1: ...' and as 'robot: {m1: ...}'; write it once"),
    ("  robot:\n    m1: {values: [3.0]}\n  robot. m1: {start: 1, stop: 2, num: 2}\n  robot.m2: [1.0, 2.0]\n",
     "grid.robot.m1: given twice, as 'robot: {m1: ...}' and as 'robot. m1: ...'; write it once"),
])
def test_a_grid_axis_written_dotted_and_nested_is_refused(tmp_path, grid, expected):
    path = write_map(tmp_path, grid)
    refused(tmp_path, path, f"{path}: {expected}")


def test_an_override_of_a_dotted_axis_replaces_it(tmp_path):
    """An override changes the axis as the file spells it: no second spelling to merge or drop."""
    path = write_map(tmp_path, "  robot.m1: [1.0, 2.0]\n  robot.m3: {start: 5, stop: 7, num: 2}\n")
    whole = load_map_spec(str(path), ["grid.robot.m3={values: [6.0, 8.0]}"])
    assert whole.axes == [("robot.m1", [1.0, 2.0]), ("robot.m3", [6.0, 8.0])]
    finer = load_map_spec(str(path), ["grid.robot.m3.num=3"])
    assert finer.axes[1] == ("robot.m3", [5.0, 6.0, 7.0])


def test_an_override_of_a_swept_key_is_refused(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP_SPEC.replace("recording: false", "recording: false, report: false"))
    refused(tmp_path, path, f"{path}: robot.m1: varied by sweep.values: the override 'robot.m1=7' would be "
                            "ignored at every point; change sweep.values instead", "robot.m1=7")
    refused(tmp_path, path, f"{path}: robot: sets robot.m1, which sweep.values varies: that part of the override "
                            "'robot={m1: 7, m2: 3}' would be ignored at every point; change sweep.values instead",
            "robot={m1: 7, m2: 3}")
    kept = validate_mapping(yaml.safe_load(path.read_text()), str(path), ["robot={m2: 3}"])  # m1 not in it: kept
    assert kept.robot.m2 == 3


def test_an_override_of_a_grid_key_is_refused(tmp_path):
    path = write_map(tmp_path, "  robot.m1: [1.0, 2.0]\n  robot:\n    m2: [1.0, 2.0]\n")
    refused(tmp_path, path, f"{path}: robot.m2: varied by grid.robot.m2: the override 'robot.m2=4' would be "
                            "ignored at every point; change grid.robot.m2 instead", "robot.m2=4")
    m = load_map_spec(str(path), ["grid.robot.m2=[4.0]", "robot.m3=6"])  # the grid's own keys, and others: fine
    assert m.axes[1] == ("robot.m2", [4.0]) and m.base.robot.m3 == 6
    point = expand_grid(m)[0]  # the command that reproduces a point keeps the map's overrides, and validates
    command = reproduce_command(m, point, ["robot.m3=6"]).split()[2:]
    assert twolink.load_spec(command[0], command[1:]).robot.m2 == 4.0


# --------------------------------------------------------------------------- 10: NaN, infinities, repeats


@pytest.mark.parametrize("grid, expected", [
    ("  robot.m1: [1.0, .nan]\n  robot.m2: [1.0, 2.0]\n", "grid.robot.m1[1]: must be a finite number (got nan)"),
    ("  robot.m1: {values: [-.inf, 1.0]}\n  robot.m2: [1.0, 2.0]\n",
     "grid.robot.m1.values[0]: must be a finite number (got -inf)"),
    ("  robot.m1: [1.0, 2.0]\n  initial.x: [[0.0, .inf]]\n", "grid.initial.x[0]: must hold only finite numbers (holds inf)"),
    ("  robot.m1: [1.0, 2.0, 1]\n  robot.m2: [1.0, 2.0]\n", "grid.robot.m1[2]: repeats grid.robot.m1[0] (1); give each value once"),
    ("  robot.m1: {start: 1, stop: 1, num: 3}\n  robot.m2: [1.0, 2.0]\n",
     "grid.robot.m1: gives the value 1 more than once, once rounded to 12 significant digits; "
     "use fewer values (num) or a larger step"),
])
def test_non_finite_and_repeated_grid_values_are_refused(tmp_path, grid, expected):
    """Rows, cache and figures key points by their values: NaN made ``run`` fail with ``KeyError: nan``."""
    path = write_map(tmp_path, grid)
    refused(tmp_path, path, f"{path}: {expected}")


# --------------------------------------------------------------------------- 11: names too long for a file name


def test_a_name_too_long_for_the_run_directory_is_refused(tmp_path):
    path = tmp_path / "long.yaml"
    path.write_text(QUICK_DROP_SPEC.replace("name: drop", "name: " + "a" * 300))
    refused(tmp_path, path, f"{path}: name: must be at most {MAX_NAME_LENGTH} characters (got 300)")


def test_the_longest_name_runs_with_overrides(tmp_path, monkeypatch):
    """The bound leaves room for ``+<hash>`` and the staging suffixes within NAME_MAX."""
    path = tmp_path / "longest.yaml"
    name = "b" * MAX_NAME_LENGTH
    path.write_text(QUICK_DROP_SPEC.replace("name: drop", f"name: {name}"))
    monkeypatch.chdir(tmp_path)
    result = invoke("run", path, "simulation.t_final=0.05", "-q")
    assert result.exit_code == 0, result.output
    [out] = (tmp_path / "runs").iterdir()
    assert out.name.startswith(name + "+") and json.loads((out / "summary.json").read_text())["name"] == name


def test_a_map_name_leaves_room_for_its_points_names(tmp_path):
    """A point is reproduced as ``name=<map>-point<index>``, which must itself be a valid name."""
    name = "m" * (MAX_NAME_LENGTH - len("-point3") + 1)
    path = write_map(tmp_path, "  robot.m1: [1.0, 2.0]\n  robot.m2: [1.0, 2.0]\n", file="long.yaml", name=name)
    refused(tmp_path, path, f"{path}: name: is too long for a map of this size: the run of its last point is named "
                            f"{'m' * 12}...mmmmm-point3 ({MAX_NAME_LENGTH + 1} characters, at most {MAX_NAME_LENGTH}); "
                            "use a shorter name")
    fits = write_map(tmp_path, "  robot.m1: [1.0, 2.0]\n  robot.m2: [1.0, 2.0]\n", file="fits.yaml", name=name[:-1])
    assert invoke("validate", fits).exit_code == 0


def test_out_paths_too_long_once_suffixed_are_refused(tmp_path):
    """Bytes, not characters: 'é' is two. The staging sibling adds '.tmp-' and 8 characters."""
    path = tmp_path / "drop.yaml"
    path.write_text(QUICK_DROP_SPEC)
    limit = NAME_MAX - len(".tmp-XXXXXXXX")
    over = tmp_path / ("é" * (limit // 2 + 1))
    one_line(invoke("run", path, "--out", over, "-q"),
             f"twolink run: {over}: the name is {limit + 2 - limit % 2} bytes; at most {limit}, so that the staging "
             f"directory (the name + .tmp-XXXXXXXX) fits in a file name ({NAME_MAX} bytes)")
    deep = tmp_path / ("c" * (NAME_MAX + 1)) / "run"
    one_line(invoke("run", path, "--out", deep, "-q"),
             f"twolink run: {deep}: the component cccccccccccc... is {NAME_MAX + 1} bytes; a file name has at most "
             f"{NAME_MAX}")
    assert [p.name for p in tmp_path.iterdir()] == ["drop.yaml"]
    fits = tmp_path / ("é" * (limit // 2))
    assert invoke("run", path, "--out", fits, "-q").exit_code == 0 and (fits / "summary.json").is_file()


# --------------------------------------------------------------------------- 12: a deleted current directory


def test_a_deleted_current_directory_is_named(tmp_path, monkeypatch):
    spec = tmp_path / "drop.yaml"
    spec.write_text(QUICK_DROP_SPEC)
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    monkeypatch.setenv("PWD", str(gone))
    gone.rmdir()
    line = f"the current directory {gone} no longer exists (deleted); cd to an existing directory or give absolute paths"
    one_line(invoke("validate", "drop.yaml"), f"twolink validate: {line}")
    one_line(invoke("run", spec, "-q"), f"twolink run: {line}")  # the default output is runs/<name>, relative
    one_line(invoke("show", "drop.yaml"), f"twolink show: {line}")
    one_line(invoke("report", "runs/drop"), f"twolink report: {line}")
    one_line(invoke("batch", spec, "-q"), f"twolink batch: {line}")
    monkeypatch.delenv("PWD")
    one_line(invoke("validate", "drop.yaml"), "twolink validate: the current directory no longer exists (deleted); "
                                              "cd to an existing directory or give absolute paths")
    assert invoke("run", spec, "--out", tmp_path / "out", "-q").exit_code == 0  # absolute paths need no cwd


# --------------------------------------------------------------------------- 13: overrides of the Python API


def test_a_str_is_one_override(tmp_path):
    result = twolink.run(DROP_SPEC, "simulation.t_final=0.1", out=tmp_path / "out")
    assert result.summary["overrides"] == ["simulation.t_final=0.1"]
    assert result.metrics["t_end"] == pytest.approx(0.1)
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["overrides"] == ["simulation.t_final=0.1"]
    assert "| overrides | `simulation.t_final=0.1` |" in (tmp_path / "out" / "report.md").read_text()
    spec = yaml.safe_load(DROP_SPEC)
    assert twolink.load_spec(spec, "robot.m1=3").robot.m1 == 3
    assert validate_mapping(spec, "<spec>", "robot.m1=3").robot.m1 == 3


@pytest.mark.parametrize("overrides, hint", [
    ([("robot.m1", 3)], "write ('robot.m1', 3) as 'robot.m1=3'"),
    ([["simulation.t_final", 1e-5]], "write ('simulation.t_final', 1e-05) as 'simulation.t_final=1.0e-05'"),
    (("robot.m1", 3), "not a (key, value) pair: write ['robot.m1=3']"),
    ({"robot.m1": 3, "robot.m2": [1, 2]}, "not a mapping: write ['robot.m1=3', 'robot.m2=[1,2]']"),
    ([b"robot.m1=3"], "not bytes"),
    (3, "not int"),
])
def test_overrides_that_are_not_strings_are_a_type_error(overrides, hint):
    spec = yaml.safe_load(QUICK_DROP_SPEC)
    for call in (lambda: twolink.run(spec, overrides), lambda: twolink.load_spec(spec, overrides),
                 lambda: twolink.load_spec(DROP_FILE, overrides), lambda: normalize_overrides(overrides)):
        with pytest.raises(TypeError, match="overrides are 'dotted.key=value' strings") as info:
            call()
        assert hint in str(info.value)


def test_a_hinted_override_means_the_pair():
    """The hint is an override that reads back as the pair's value."""
    spec = yaml.safe_load(QUICK_DROP_SPEC)
    with pytest.raises(TypeError) as info:
        twolink.load_spec(spec, [("simulation.max_step", 1e-5)])
    hinted = str(info.value).rsplit(" as ", 1)[1].strip("'")
    assert twolink.load_spec(spec, hinted).simulation.max_step == 1e-5
    with pytest.raises(SpecError):  # a string without '=' is still a spec problem, not a type error
        twolink.load_spec(spec, ["robot.m1"])
