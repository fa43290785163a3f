"""``twolink batch --compare`` compares results of the same resolved spec only: a reference made
from another spec (its ``spec_hash`` differs) fails the compare with one line saying so, per spec.
Before, only the outcome and metrics were compared, so a reference of an edited spec whose
numbers happened to agree passed."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from twolink.cli import main
from twolink.experiment.batch import compare_summaries

SPEC = """\
name: {name}
initial: {{y: 0.2, theta1: 0.81, theta2: 1.02}}
controller: {{type: zero}}
simulation: {{t_final: {t_final}}}
outputs: {{recording: false, report: false}}
"""


def invoke(*args: object):  # noqa: ANN201
    return CliRunner().invoke(main, [str(a) for a in args])


def test_a_reference_of_another_spec_fails_the_compare(tmp_path: Path) -> None:
    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "a.yaml").write_text(SPEC.format(name="alpha", t_final=0.3))
    (specs / "b.yaml").write_text(SPEC.format(name="beta", t_final=0.3))
    assert invoke("batch", specs, "--out-root", tmp_path / "ref").exit_code == 0
    ref_hash = json.loads((tmp_path / "ref" / "alpha" / "summary.json").read_text())["spec_hash"]
    # alpha's resolved spec changes in a way that moves no result (its description): the numbers agree
    (specs / "a.yaml").write_text(SPEC.format(name="alpha", t_final=0.3).replace(
        "outputs:", "description: edited\noutputs:"))
    result = invoke("batch", specs, "--out-root", tmp_path / "fresh", "--compare", tmp_path / "ref")
    assert result.exit_code == 1, result.output
    fresh_hash = json.loads((tmp_path / "fresh" / "alpha" / "summary.json").read_text())["spec_hash"]
    assert fresh_hash != ref_hash
    ref_file = tmp_path / "ref" / "alpha" / "summary.json"
    line = (f"{specs / 'a.yaml'}: compare with {ref_file}: ref spec changed: {fresh_hash[:12]} vs "
            f"{ref_hash[:12]} (spec_hash of this run's resolved spec vs the reference's; results of "
            "different specs are not comparable: regenerate the reference)")
    assert [ln.strip() for ln in result.output.splitlines() if "compare with" in ln] == [line]  # beta compares fine
    table = {ln.split()[0]: ln for ln in result.output.splitlines() if ln.startswith(str(specs))}
    assert "ref differs" in table[str(specs / "a.yaml")] and "ref ok" in table[str(specs / "b.yaml")]


def test_compare_summaries_checks_the_hash_before_the_numbers() -> None:
    ref = {"spec_hash": "a" * 64, "outcome": "fell", "metrics": {"t_end": 0.3}}
    assert compare_summaries(dict(ref), ref) == []
    assert compare_summaries({**ref, "metrics": {"t_end": 0.4}}, ref)[0].startswith("metrics.t_end: 0.4")
    changed = compare_summaries({**ref, "spec_hash": "b" * 64, "metrics": {"t_end": 0.4}}, ref)
    assert changed == [f"ref spec changed: {'b' * 12} vs {'a' * 12} (spec_hash of this run's resolved spec vs "
                       "the reference's; results of different specs are not comparable: regenerate the reference)"]
    assert compare_summaries(ref, {k: v for k, v in ref.items() if k != "spec_hash"})[0].startswith(
        f"ref spec changed: {'a' * 12} vs none")


def test_a_reference_summary_that_is_not_an_object_fails_the_compare_in_one_line(tmp_path: Path) -> None:
    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "a.yaml").write_text(SPEC.format(name="alpha", t_final=0.3))
    ref = tmp_path / "ref" / "alpha"
    ref.mkdir(parents=True)
    (ref / "summary.json").write_text("[1, 2]")
    result = invoke("batch", specs, "--out-root", tmp_path / "fresh", "--compare", tmp_path / "ref")
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and result.exception is None or isinstance(result.exception, SystemExit)
    assert "a summary is not a JSON object" in result.output
