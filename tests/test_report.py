"""report.md: rendered only from the saved summary/spec/events, deterministic, reproduced byte for
byte by ``twolink report RUN_DIR``; the paper comparison is computed from the measured values."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from helpers import FORCES_SPEC, SWEEP_SPEC

from twolink.cli import main
from twolink.experiment.kinds import simulate as simulate_kind
from twolink.experiment.loader import load_spec
from twolink.experiment.runner import run_experiment
from twolink.outputs.dataset import read_json
from twolink.outputs.report import flatten_metrics, format_value, paper_comparison, render_report

REGULATOR = """\
name: slide
description: sliding gait, short
initial: {equilibrium: true}
controller: {type: regulator, orbit: {amplitude: 0.15}}
simulation: {t_final: 1.5}
outputs: {recording: false}
expect:
  - {metric: outcome, equals: slid}
  - {metric: slide_count, min: 100}
"""

FORCES, SWEEP = FORCES_SPEC, SWEEP_SPEC


def make_run(tmp: Path, text: str) -> Path:
    path = tmp / "spec.yaml"
    path.write_text(text)
    run_experiment(load_spec(path), tmp / "run", quiet=True, spec_path=str(path))
    return tmp / "run"


@pytest.fixture(scope="module")
def slide_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run(tmp_path_factory.mktemp("slide"), REGULATOR)


def snapshot(run_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*"))
            if p.suffix in (".md", ".png")}


# --------------------------------------------------------------------------- twolink report


@pytest.mark.parametrize("text", [FORCES, SWEEP], ids=["orbit_forces", "sweep"])
def test_report_command_reproduces_other_kinds(tmp_path: Path, text: str) -> None:
    run_dir = make_run(tmp_path, text)
    before = snapshot(run_dir)
    for name in [n for n in before if n.endswith(".md")]:
        (run_dir / name).write_text("stale")
    result = CliRunner().invoke(main, ["report", str(run_dir)])
    assert result.exit_code == 0, result.output
    assert snapshot(run_dir) == before


def test_report_command_reproduces_report_byte_for_byte(slide_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = snapshot(slide_dir)
    assert set(before) == {"report.md", "configuration.png", "frames.png", "forces_time.png"}
    for name in before:
        (slide_dir / name).unlink()

    def no_simulation(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise AssertionError("twolink report must not simulate")

    monkeypatch.setattr(simulate_kind, "simulate", no_simulation)
    result = CliRunner().invoke(main, ["report", str(slide_dir)])
    assert result.exit_code == 0, result.output
    assert snapshot(slide_dir) == before


def test_report_command_errors(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["report", str(tmp_path / "missing")])
    assert result.exit_code == 2 and "no such run directory" in result.stderr
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code == 2 and "summary.json" in result.stderr and "Traceback" not in result.output


# --------------------------------------------------------------------------- contents


def test_report_sections_come_from_the_summary(slide_dir: Path) -> None:
    text = (slide_dir / "report.md").read_text()
    summary = read_json(slide_dir / "summary.json")
    for heading in ("# slide", "## What was run", "## Outcome", "## Compared with the paper", "## Events",
                    "## Metrics", "## Figures", "## Expectations", "## Resolved spec", "## Versions"):
        assert heading in text
    assert "sliding gait, short" in text
    assert f"**{summary['outcome']}**" in text
    m = summary["metrics"]
    assert f"| slide_count | {m['slide_count']} |" in text
    assert f"| max_tracking_error_theta1 | {format_value(m['max_tracking_error_theta1'])} | rad |" in text
    assert "**FAIL**: slide_count" in text and "1 of 2 passed" in text
    assert summary["provenance"]["timestamp_utc"] not in text
    # Nothing that changes without the results changing: no git commit or dirty flag.
    if summary["provenance"]["git_commit"]:
        assert summary["provenance"]["git_commit"] not in text and "(uncommitted changes)" not in text
    spec_block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    assert yaml.safe_load(spec_block) == yaml.safe_load((slide_dir / "spec.yaml").read_text())
    events = read_json(slide_dir / "events.json")
    assert text.count("| cone_exit |") == sum(e["kind"] == "cone_exit" for e in events)


HOP_SUMMARY = {
    "name": "hop", "kind": "simulate", "controller": "hop", "outcome": "hopped", "message": "reached t_final",
    "metrics": {
        "takeoff_time": 0.63, "slides_before_takeoff": 2, "takeoff_tracking_error": 0.02, "n": 1,
        "delta_theta1": 2 * math.pi, "delta_theta2": -2 * math.pi, "landing_error_theta1": 1e-9,
        "landing_error_theta2": 2e-9, "min_clearance_foot": 0.01, "advance": 0.41,
        "final_distance_from_equilibrium": 1e-5, "plan": {"n": 1, "U": [1.0, 2.0]},
        "bounces_after_landing": 0, "flight_time_after_landing": 0.0,
    },
    "robot": {"m1": 2.0}, "spec_hash": "abc", "overrides": [], "expectations": [],
    "provenance": {"twolink": "0.1.0", "wall_time_s": 12.345, "timestamp_utc": "2000-01-01T00:00:00+00:00"},
}
HOP_SPEC = {"name": "hop", "kind": "simulate", "controller": {"type": "hop"}}


def verdicts(summary: dict) -> list[str]:
    return [row[2] for row in paper_comparison(summary)[1]]


def test_hop_comparison_is_computed_from_the_metrics() -> None:
    assert verdicts(HOP_SUMMARY) == ["agrees"] * 9
    changed = copy.deepcopy(HOP_SUMMARY)
    changed["metrics"].update(advance=1.234567, n=2, delta_theta2=-4 * math.pi, slides_before_takeoff=0,
                              bounces_after_landing=1, flight_time_after_landing=0.0126)
    v = verdicts(changed)
    assert v.count("differs") == 4
    text = render_report(changed, HOP_SPEC, [], [])
    assert "advance 1.235 m | differs" in text
    missing = copy.deepcopy(HOP_SUMMARY)
    del missing["metrics"]["advance"]
    assert "n.a." in verdicts(missing)
    no_hop = {**HOP_SUMMARY, "metrics": {}}
    assert verdicts(no_hop) == ["differs"]


def test_sliding_and_forces_comparisons() -> None:
    slide = {"kind": "simulate", "controller": "regulator", "metrics": {
        "slide_count": 7, "slide_interval": 0.71, "orbit_period": 0.713, "slide_direction": "+x",
        "left_ground": False, "max_tracking_error_theta1": 0.01, "max_tracking_error_theta2": 0.02}}
    assert verdicts(slide) == ["agrees"] * 4
    slide["metrics"].update(slide_direction="both", left_ground=True, slide_interval=1.4)
    assert verdicts(slide)[:3] == ["differs"] * 3
    forces = {"kind": "orbit_forces", "metrics": {
        "cone_exit_amplitude": 0.12, "negative_fy_amplitude": 0.24,
        "orbits": [{"amplitude": 0.15, "leaves_cone_sides": ["left"], "min_Fy": 50.0},
                   {"amplitude": 0.35, "leaves_cone_sides": ["left"], "min_Fy": -46.0}]}}
    assert verdicts(forces) == ["agrees"] * 4
    forces["metrics"]["orbits"][0]["leaves_cone_sides"] = ["left", "right"]
    forces["metrics"]["orbits"][1]["min_Fy"] = 3.0
    assert verdicts(forces) == ["differs", "agrees", "differs", "agrees"]
    assert paper_comparison({"kind": "simulate", "controller": "zero", "metrics": {}}) == ("", [])


def test_render_report_is_deterministic_and_hides_wall_time() -> None:
    figures = [("the configuration", "configuration.png")]
    events = [{"t": 0.5, "kind": "liftoff", "mode_before": "slide", "mode_after": "flight", "detail": {}},
              {"t": 0.9, "kind": "touchdown", "mode_before": "flight", "mode_after": "slide",
               "detail": {"direction": 1, "impulse": [-1.0, 2.0]}}]
    a = render_report(HOP_SUMMARY, HOP_SPEC, events, figures)
    assert a == render_report(copy.deepcopy(HOP_SUMMARY), dict(HOP_SPEC), list(events), list(figures))
    assert "12.345" not in a and "2000-01-01" not in a
    assert "![the configuration](configuration.png)" in a
    assert "| 0.9 | touchdown | flight → slide | slides +x, impulse [-1, 2] N s |" in a
    assert a.endswith("\n")


def test_markdown_table_escapes_header_and_cells() -> None:
    """One table writer for every report (the gait kind's headers hold |λ|): pipes and newlines are
    escaped in the header as in the cells, and a non-text cell is shown by `format_value`."""
    from twolink.outputs.report import markdown_table

    assert markdown_table(["#", "|λ|"], [[1, "a|b\nc"], [None, 0.1234567891]]) == [
        "| # | \\|λ\\| |", "| --- | --- |", "| 1 | a\\|b c |", "| — | 0.123457 |"]


def test_flatten_metrics() -> None:
    flat = dict(flatten_metrics({"a": {"b": 1, "c": {"d": 2}}, "l": [1, 2], "o": [{"x": 1}], "e": {}}))
    assert flat == {"a.b": 1, "a.c.d": 2, "l": [1, 2], "o.0.x": 1, "e": {}}


def test_what_was_run_shows_a_drop_and_the_smooth_references() -> None:
    from twolink.experiment.loader import load_spec
    from twolink.outputs.report import controller_rows, simulation_rows

    drop = load_spec("experiments/hop-drop.yaml").resolved_dict()
    assert dict(simulation_rows(drop))["initial state"] == (
        "the equilibrium pose at x = 0 m, the foot 0.02 m above the ground (a drop)")
    assert dict(controller_rows({}, drop))["smooth references"] == (
        "recovery_time 0.1 s (from the landing state to the equilibrium); "
        "excitation_time 0.1 s (from where an excitation starts onto the orbit)")
    paper = load_spec("experiments/hop.yaml").resolved_dict()
    assert "smooth references" not in dict(controller_rows({}, paper))
    assert dict(simulation_rows(paper))["initial state"] == "standing equilibrium at x = 0 m"
