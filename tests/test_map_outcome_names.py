"""A map's ``expect`` can name every outcome a point can have, ``invalid`` included, and each
count is there (zero or not). Before, ``outcome_counts.invalid`` was refused by validation (the
known outcome counts were a sweep's), and a count of an outcome no point had was missing, so
``{metric: outcome_counts.invalid, equals: 0}`` could not hold."""

from __future__ import annotations

import copy

import pytest

from twolink.experiment.build import BuildError
from twolink.experiment.checks import check_expectation_names
from twolink.experiment.loader import validate_mapping
from twolink.experiment.map_run import run_map
from twolink.experiment.metrics import MAP_POINT_OUTCOMES, SIMULATION_OUTCOMES
from helpers import DROP_MAP_BASE

#: Two masses m1, one of them not a valid spec (m1 must be > 0): one point is ``invalid``.
DROP_MAP = {**DROP_MAP_BASE, "outputs": {"recording": False, "report": False},
            "grid": {"robot.m1": [2.0, -1.0], "robot.m3": [7.0]}}


def _spec(expect):
    data = copy.deepcopy(DROP_MAP)
    data["expect"] = expect
    return validate_mapping(data)


def test_every_point_outcome_is_nameable() -> None:
    assert MAP_POINT_OUTCOMES == SIMULATION_OUTCOMES | {"build_error", "invalid"}
    for outcome in sorted(MAP_POINT_OUTCOMES):
        check_expectation_names(_spec([{"metric": f"outcome_counts.{outcome}", "min": 0}]))
    with pytest.raises(BuildError, match=r"outcome_counts has no 'invalidd'; did you mean 'outcome_counts.invalid'"):
        check_expectation_names(_spec([{"metric": "outcome_counts.invalidd", "min": 0}]))


def test_a_sweep_still_cannot_name_invalid() -> None:
    """A sweep's every value must give a valid spec: its points are never invalid."""
    sweep = validate_mapping({"name": "s", "kind": "sweep", "initial": {"y": 0.1, "theta1": 0.81, "theta2": 1.02},
                              "controller": {"type": "zero"}, "sweep": {"parameter": "robot.m1", "values": [1.0, 2.0]},
                              "expect": [{"metric": "outcome_counts.invalid", "equals": 0}]})
    with pytest.raises(BuildError, match="outcome_counts has no 'invalid'"):
        check_expectation_names(sweep)


def test_the_counts_hold_in_a_run(tmp_path) -> None:
    spec = _spec([{"metric": "outcome_counts.invalid", "equals": 1},
                  {"metric": "outcome_counts.completed", "equals": 1},
                  {"metric": "outcome_counts.build_error", "equals": 0},
                  {"metric": "outcome_counts.hopped", "equals": 0}])
    result = run_map(spec, tmp_path / "out", quiet=True, use_cache=False)
    assert [r["outcome"] for r in result.rows] == ["completed", "invalid"]
    counts = result.summary["metrics"]["outcome_counts"]
    assert set(counts) == MAP_POINT_OUTCOMES and sum(counts.values()) == 2
    assert [e["passed"] for e in result.summary["expectations"]] == [True] * 4, result.summary["expectations"]
    assert result.failures == []


def test_the_map_metrics_themselves_count_every_outcome() -> None:
    """The zeros are filled where the counts are made (`map_analysis.map_metrics`), so every
    caller of it (a run, a re-rendered report) has them."""
    from twolink.experiment.map_analysis import map_metrics

    rows = [{"index": 0, "outcome": "fell", "reason": "", "robot.m1": 2.0},
            {"index": 1, "outcome": "invalid", "reason": "robot.m1", "robot.m1": -1.0}]
    counts = map_metrics(rows, ["robot.m1"], "simulate", "zero")["outcome_counts"]
    assert set(counts) == set(MAP_POINT_OUTCOMES)
    assert counts["fell"] == 1 and counts["invalid"] == 1 and sum(counts.values()) == 2
    assert list(counts) == sorted(counts)
