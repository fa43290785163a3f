"""The map point cache: an entry that does not check is a miss with one warning (issue 19, item 5).

Before: a forged entry (outcome ``hopped``, advance 99 m) became the map's best point, and an
entry ``{}`` or with wrongly typed fields failed the whole map (exit 1, no file named) or was
dropped silently.
"""

from __future__ import annotations

import copy
import json
import logging
import shutil
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from helpers import DROP_MAP_BASE
from twolink.cli import main
from twolink.experiment.loader import validate_mapping
from twolink.experiment.map_run import PointCache, _checksum, run_map
from twolink.experiment.points import MAP_COLUMNS

DROP_MAP = {**copy.deepcopy(DROP_MAP_BASE), "grid": {"robot.m1": [1.0, 2.0, 3.0], "robot.m3": [5.0, 6.0, 7.0]}}


def _cli(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def clean_map(tmp_path_factory):
    """The drop map computed without a cache (the reference) and a cache filled by a first run."""
    root = tmp_path_factory.mktemp("cache")
    spec = validate_mapping(copy.deepcopy(DROP_MAP))
    clean = run_map(spec, root / "clean", quiet=True, use_cache=False)
    first = run_map(spec, root / "first", quiet=True, cache_dir=root / "cache")
    assert first.computed == 9 and first.rows == clean.rows
    return spec, clean, root / "cache"


@pytest.fixture
def warnings_seen():
    """The ``twolink`` logger's warnings (the CLI stops it propagating to pytest's caplog)."""
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = records.append  # type: ignore[method-assign]
    logger = logging.getLogger("twolink")
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING)
    try:
        yield records
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def _entries(cache: Path) -> list[Path]:
    return sorted(cache.rglob("*.json"))


def _rewrite(path: Path, edit, *, checksum: bool) -> None:
    """Edit the entry at ``path``; with ``checksum``, recompute its checksum (so that only the
    schema can catch the edit)."""
    entry = json.loads(path.read_text())
    edit(entry)
    if checksum:
        entry["checksum"] = _checksum(entry["key"], entry["code_version"], entry["row"])
    path.write_text(json.dumps(entry))


def _other_points_entry(path: Path, others: list[Path]) -> None:
    path.write_text(next(p for p in others if p != path).read_text())


DAMAGES = {
    "forged hop": lambda p, _: _rewrite(p, lambda e: e["row"].update(outcome="hopped", reason="hopped", advance=99.0),
                                        checksum=False),
    "empty entry": lambda p, _: p.write_text("{}"),
    "empty row": lambda p, _: _rewrite(p, lambda e: e.update(row={}), checksum=True),
    "advance a string": lambda p, _: _rewrite(p, lambda e: e["row"].update(advance="99 m"), checksum=True),
    "count a float": lambda p, _: _rewrite(p, lambda e: e["row"].update(bounces_after_landing=1.5), checksum=True),
    "outcome a number": lambda p, _: _rewrite(p, lambda e: e["row"].update(outcome=3), checksum=True),
    "row not an object": lambda p, _: _rewrite(p, lambda e: e.update(row=[1, 2]), checksum=False),
    "another point's entry": _other_points_entry,
    "not JSON": lambda p, _: p.write_text("{not json"),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_bad_cache_entry_is_a_miss_with_one_warning(clean_map, tmp_path, warnings_seen, damage) -> None:
    spec, clean, filled = clean_map
    cache = Path(shutil.copytree(filled, tmp_path / "cache"))
    entries = _entries(cache)
    assert len(entries) == 9
    bad = entries[4]
    DAMAGES[damage](bad, entries)
    result = run_map(spec, tmp_path / "out", quiet=True, cache_dir=cache)
    assert [r.getMessage() for r in warnings_seen if str(bad) in r.getMessage()] == [
        r.getMessage() for r in warnings_seen]
    assert len(warnings_seen) == 1 and "point cache entry not used" in warnings_seen[0].getMessage()
    assert (result.computed, result.cached) == (1, 8)
    assert result.rows == clean.rows  # the map's result is a clean run's
    assert result.summary["metrics"] == clean.summary["metrics"]
    again = run_map(spec, tmp_path / "again", quiet=True, cache_dir=cache)  # the entry was written again
    assert (again.computed, again.cached) == (0, 9) and again.rows == clean.rows and len(warnings_seen) == 1


def test_the_cli_names_the_bad_entry_and_succeeds(clean_map, tmp_path) -> None:
    _, clean, filled = clean_map
    cache = Path(shutil.copytree(filled, tmp_path / "cache"))
    bad = _entries(cache)[0]
    bad.write_text("{}")
    spec = tmp_path / "drop.yaml"
    spec.write_text(yaml.safe_dump(DROP_MAP, sort_keys=False))
    result = _cli("run", spec, "--out", tmp_path / "out", "--cache-dir", cache)
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if "point cache" in line]
    assert len(lines) == 1 and str(bad) in lines[0], result.output
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["metrics"] == clean.summary["metrics"]


def test_an_entry_records_its_key_code_version_and_checksum(tmp_path) -> None:
    cache = PointCache(tmp_path, "0.1.0+0123456789abcdef")
    row = {**dict.fromkeys(MAP_COLUMNS), "outcome": "fell", "reason": "fell", "message": "fell at 0.3 s",
           "t_end": 0.3, "n": 2}
    cache.put("ab" * 32, row)
    entry = json.loads(cache._path("ab" * 32).read_text())
    assert entry == {"key": "ab" * 32, "code_version": "0.1.0+0123456789abcdef", "row": row,
                     "checksum": _checksum("ab" * 32, "0.1.0+0123456789abcdef", row)}
    assert cache.get("ab" * 32) == row
    assert [p.name for p in cache._path("ab" * 32).parent.iterdir()] == [f"{'ab' * 32}.json"]  # no temporary left
