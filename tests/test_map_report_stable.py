"""A map's report.md depends only on the spec and the results, not on the code version (the
point cache's key) or on how its points ran: before, it printed the code-version hash and
the computed / cached counts, so ``reports/hop-map/report.md`` changed on every code edit."""

from __future__ import annotations

import copy

import pytest

from twolink.experiment import map_run, points
from twolink.experiment.loader import validate_mapping
from twolink.experiment.map_run import run_map
from helpers import DROP_MAP_BASE

DROP_MAP = {**DROP_MAP_BASE, "grid": {"robot.m1": [1.0, 2.0], "robot.m3": [5.0, 7.0]}}


def test_report_is_the_same_for_another_code_version_and_a_warm_cache(tmp_path, monkeypatch):
    spec = validate_mapping(copy.deepcopy(DROP_MAP))
    cache = tmp_path / "cache"
    cold = run_map(spec, tmp_path / "cold", quiet=True, cache_dir=cache)
    warm = run_map(spec, tmp_path / "warm", quiet=True, cache_dir=cache)
    assert (cold.computed, warm.cached) == (4, 4)
    version = points.code_version()
    monkeypatch.setattr(points, "code_version", lambda: "0.0.0+0123456789abcdef")
    monkeypatch.setattr(map_run, "code_version", lambda: "0.0.0+0123456789abcdef")
    other = run_map(spec, tmp_path / "other", quiet=True, cache_dir=cache)
    assert other.computed == 4 and other.summary["code_version"] == "0.0.0+0123456789abcdef"
    reports = [(tmp_path / d / "report.md").read_text() for d in ("cold", "warm", "other")]
    assert reports[0] == reports[1] == reports[2]
    assert cold.summary["code_version"] not in reports[0] and "0123456789abcdef" not in reports[2]
    assert "A map of 4 points (simulate runs, controller zero), 0 invalid." in reports[0]
    # still recorded in summary.json, with how the points ran
    assert cold.summary["code_version"] == warm.summary["code_version"] == version
    assert cold.summary["points"] == {"total": 4, "computed": 4, "cached": 0, "invalid": 0}
    assert warm.summary["points"]["cached"] == 4
