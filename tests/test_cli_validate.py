"""The CLI: ``twolink validate``, ``show``, ``run`` and ``--version`` through click's CliRunner."""

from __future__ import annotations

import textwrap
import types
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

import twolink
from twolink.cli import main
from twolink.experiment.loader import load_spec

VALID = """\
name: hop
robot:
  m1: 2.0
initial:
  theta1: 0.81
  theta2: 1.02
controller:
  type: hop
  phi: pi - 0.5
  orbit: {amplitude: 0.2}
simulation:
  t_final: 2.0
"""


def write(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def invoke(*args: str) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def edited(old: str, new: str) -> str:
    assert old in VALID
    return VALID.replace(old, new)


def assert_invalid(result: Result, *fragments: str) -> None:
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    for fragment in fragments:
        assert fragment in result.stderr, result.stderr
    assert "OK " not in result.stdout


# --------------------------------------------------------------------------- basics


def test_version() -> None:
    result = invoke("--version")
    assert result.exit_code == 0
    assert twolink.__version__ in result.output


def test_help_lists_commands() -> None:
    result = invoke("--help")
    assert result.exit_code == 0
    for command in ("validate", "show", "run"):
        assert command in result.output


def test_valid_spec_exits_0(tmp_path: Path) -> None:
    path = write(tmp_path, VALID)
    result = invoke("validate", path)
    assert result.exit_code == 0, result.output
    assert result.stdout == f"OK {path}\n"
    assert result.stderr == ""


def test_quiet_and_verbose(tmp_path: Path) -> None:
    path = write(tmp_path, VALID)
    assert invoke("-q", "validate", path).stdout == ""
    verbose = invoke("-v", "validate", path)
    assert verbose.exit_code == 0 and "spec_hash" in verbose.stdout
    assert invoke("-q", "-v", "validate", path).exit_code == 2


def test_example_drop_spec_validates() -> None:
    path = Path(__file__).resolve().parents[1] / "experiments" / "drop.yaml"
    result = invoke("validate", path)
    assert result.exit_code == 0, result.output


def test_mixed_valid_and_invalid(tmp_path: Path) -> None:
    good = write(tmp_path, VALID, "good.yaml")
    bad = write(tmp_path, edited("m1: 2.0", "m1: -1"), "bad.yaml")
    result = invoke("validate", good, bad)
    assert result.exit_code == 2
    assert f"OK {good}" in result.stdout
    assert f"{bad}: robot.m1: must be > 0 (got -1)" in result.stderr


# --------------------------------------------------------------------------- file-level errors


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    assert_invalid(invoke("validate", path), f"{path}: file not found")


def test_directory_is_not_a_spec_but_validate_expands_one(tmp_path: Path) -> None:
    assert_invalid(invoke("show", tmp_path), "is a directory")
    assert_invalid(invoke("validate", tmp_path), "no *.yaml specs")
    write(tmp_path, VALID, "a.yaml")
    result = invoke("validate", tmp_path)
    assert result.exit_code == 0 and f"OK {tmp_path / 'a.yaml'}" in result.stdout


def test_unreadable_file(tmp_path: Path) -> None:
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"name: \xff\xfe\n")
    assert_invalid(invoke("validate", path), f"{path}: cannot read file")


def test_yaml_syntax_error_reports_line(tmp_path: Path) -> None:
    path = write(tmp_path, edited("  orbit: {amplitude: 0.2}", "  orbit: {amplitude: 0.2"))
    result = invoke("validate", path)
    assert_invalid(result, f"{path}: YAML syntax error at line")
    # The unclosed flow mapping (line 10) is noticed on the next line.
    assert "at line 11, column" in result.stderr
    assert "while parsing a flow mapping at line 10" in result.stderr


def test_yaml_syntax_error_bad_indent(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nrobot:\n  m1: 2\n   m2: 3\n")
    result = invoke("validate", path)
    assert_invalid(result, "YAML syntax error at line 4, column")


def test_top_level_not_a_mapping(tmp_path: Path) -> None:
    assert_invalid(invoke("validate", write(tmp_path, "- a\n- b\n")),
                   "top level must be a mapping of spec keys (got a list)")
    assert_invalid(invoke("validate", write(tmp_path, "", "empty.yaml")), "file is empty")


def test_duplicate_key(tmp_path: Path) -> None:
    path = write(tmp_path, edited("  m1: 2.0\n", "  m1: 2.0\n  m1: 3.0\n"))
    assert_invalid(invoke("validate", path), "robot.m1: duplicate key (line 4; first given at line 3)")


# --------------------------------------------------------------------------- value errors


def test_wrong_type(tmp_path: Path) -> None:
    path = write(tmp_path, edited("m1: 2.0", "m1: heavy"))
    assert_invalid(invoke("validate", path), f"{path}: robot.m1: must be a number (got 'heavy')")


def test_wrong_type_section(tmp_path: Path) -> None:
    path = write(tmp_path, edited("  t_final: 2.0\n", "  - 2.0\n"))
    assert_invalid(invoke("validate", path), "simulation: must be a mapping (got a list)")


def test_unknown_key_suggests(tmp_path: Path) -> None:
    path = write(tmp_path, edited("m1: 2.0", "mass1: 2.0"))
    assert_invalid(invoke("validate", path), f"{path}: robot.mass1: unknown key; did you mean 'm1'?")


def test_unknown_top_level_key_suggests(tmp_path: Path) -> None:
    path = write(tmp_path, VALID.replace("simulation:", "simulaton:"))
    assert_invalid(invoke("validate", path), "simulaton: unknown key; did you mean 'simulation'?")


def test_unknown_nested_key_suggests(tmp_path: Path) -> None:
    path = write(tmp_path, edited("orbit: {amplitude: 0.2}", "orbit: {amplitud: 0.2}"))
    assert_invalid(invoke("validate", path),
                   "controller.orbit.amplitud: unknown key; did you mean 'amplitude'?")


def test_missing_required_key(tmp_path: Path) -> None:
    path = write(tmp_path, VALID.replace("name: hop\n", ""))
    assert_invalid(invoke("validate", path), f"{path}: name: required key missing")


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("m1: 2.0", "m1: 0", "robot.m1: must be > 0 (got 0)"),
        ("m1: 2.0", "m1: -1", "robot.m1: must be > 0 (got -1)"),
        ("m1: 2.0", "m3: -7", "robot.m3: must be > 0 (got -7)"),
        ("m1: 2.0", "l1: 0.0", "robot.l1: must be > 0 (got 0)"),
        ("m1: 2.0", "l2: -0.75", "robot.l2: must be > 0 (got -0.75)"),
        ("m1: 2.0", "mu_s: 0.3", "robot.mu_d: must be <= mu_s (got mu_d=0.4 > mu_s=0.3)"),
        ("m1: 2.0", "mu_d: 0.6",
         "robot.mu_d: must be <= mu_s"),
        ("  t_final: 2.0\n", "  t_final: 2.0\n  rtol: -1.0e-9\n",
         "simulation.rtol: must be > 0 (got -1e-09)"),
        ("  t_final: 2.0\n", "  t_final: 2.0\n  atol: 0\n", "simulation.atol: must be > 0 (got 0)"),
        ("  phi: pi - 0.5\n", "  phi: pi - 0.5\n  singular_tol: -1.0e-6\n",
         "controller.singular_tol: must be > 0"),
        ("t_final: 2.0", "t_final: 0", "simulation.t_final: must be > 0 (got 0)"),
        ("t_final: 2.0", "t_final: -1.5", "simulation.t_final: must be > 0 (got -1.5)"),
        ("t_final: 2.0", "method: euler", "simulation.method: must be one of 'compiled', 'RK45', 'DOP853' or 'RK23'"),
        ("type: hop", "type: pid", "controller.type: must be one of 'zero', 'constant', 'regulator', 'hop'"),
        ("orbit: {amplitude: 0.2}", "poles: [-5, -5, 1, -5]", "controller.poles[2]: must be < 0 (got 1)"),
        ("orbit: {amplitude: 0.2}", "orbit: {amplitude: pi}", "controller.orbit.amplitude: must be in [0, pi)"),
        ("orbit: {amplitude: 0.2}", "flight: {n_max: 0}", "controller.flight.n_max: must be >= 1 (got 0)"),
        ("phi: pi - 0.5", "phi: __import__('os')", "controller.phi: invalid angle expression"),
    ],
)
def test_invalid_values(tmp_path: Path, old: str, new: str, message: str) -> None:
    path = write(tmp_path, edited(old, new))
    assert_invalid(invoke("validate", path), f"{path}: {message}")


def test_equilibrium_with_theta1_given(tmp_path: Path) -> None:
    path = write(tmp_path, edited("  theta1: 0.81\n  theta2: 1.02\n", "  equilibrium: true\n  theta1: 0.81\n"))
    assert_invalid(invoke("validate", path),
                   f"{path}: initial.theta1: must not be given with equilibrium: true")


def test_equilibrium_needs_phi(tmp_path: Path) -> None:
    path = write(tmp_path, edited("  theta1: 0.81\n  theta2: 1.02\n", "  equilibrium: true\n")
                 .replace("type: hop\n  phi: pi - 0.5\n  orbit: {amplitude: 0.2}\n", "type: zero\n"))
    assert_invalid(invoke("validate", path), "initial.equilibrium: needs a controller with phi")


def test_mass_below_ground(tmp_path: Path) -> None:
    # theta1 = pi points link 1 straight down from a foot on the ground.
    path = write(tmp_path, edited("theta1: 0.81", "theta1: pi"))
    assert_invalid(invoke("validate", path), f"{path}: initial: joint (m2) starts below the ground")


def test_angle_expression_in_file(tmp_path: Path) -> None:
    path = write(tmp_path, edited("theta1: 0.81", "theta1: pi/4 - 0.1"))
    assert invoke("validate", path).exit_code == 0
    assert load_spec(path).initial.theta1 == pytest.approx(0.6853981633974483)


def test_several_problems_one_line_each(tmp_path: Path) -> None:
    path = write(tmp_path, edited("m1: 2.0", "m1: -1\n  l1: 0").replace("t_final: 2.0", "t_final: 0"))
    result = invoke("validate", path)
    assert_invalid(result)
    assert result.stderr.splitlines() == [
        f"{path}: robot.m1: must be > 0 (got -1)",
        f"{path}: robot.l1: must be > 0 (got 0)",
        f"{path}: simulation.t_final: must be > 0 (got 0)",
    ]


# --------------------------------------------------------------------------- show and overrides


def test_show_round_trips(tmp_path: Path) -> None:
    path = write(tmp_path, VALID)
    result = invoke("show", path)
    assert result.exit_code == 0, result.output
    assert "phi: 2.641592653589793" in result.stdout
    resolved = write(tmp_path, result.stdout, "resolved.yaml")
    original, again = load_spec(path), load_spec(resolved)
    assert again == original
    assert again.spec_hash() == original.spec_hash()
    assert invoke("show", resolved).stdout == result.stdout


def test_show_with_overrides(tmp_path: Path) -> None:
    path = write(tmp_path, VALID)
    result = invoke("show", path, "robot.m1=3", "controller.poles=[-4,-4,-4,-4]")
    assert result.exit_code == 0, result.output
    assert "m1: 3.0" in result.stdout
    assert "poles: [-4.0, -4.0, -4.0, -4.0]" in result.stdout
    spec = load_spec(write(tmp_path, result.stdout, "resolved.yaml"))
    assert spec.robot.m1 == 3.0 and spec.controller.poles == [-4.0] * 4


def test_show_invalid_override_value(tmp_path: Path) -> None:
    path = write(tmp_path, VALID)
    assert_invalid(invoke("show", path, "robot.m1=-1"),
                   f"{path}: robot.m1: must be > 0 (got -1) (from override 'robot.m1=-1')")
    assert_invalid(invoke("show", path, "controller.poles=[-4,-4]"),
                   "controller.poles: must be exactly 4 poles (got 2)")
    assert_invalid(invoke("show", path, "robot.mass1=3"), "robot.mass1: unknown key; did you mean 'm1'?")


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("robot.m1", "<override>: malformed override 'robot.m1': expected dotted.key=value"),
        ("=3", "<override>: malformed override '=3': empty key"),
        ("robot..m1=3", "<override>: malformed override 'robot..m1=3': empty key"),
        ("robot.m1=[1", "<override>: override 'robot.m1=[1': value is not valid YAML"),
        ("name.x=1", "<override>: cannot set 'name.x': 'name' is 'hop', not a mapping"),
    ],
)
def test_malformed_override(tmp_path: Path, override: str, message: str) -> None:
    assert_invalid(invoke("show", write(tmp_path, VALID), override), message)


def test_show_bad_spec(tmp_path: Path) -> None:
    assert_invalid(invoke("show", tmp_path / "missing.yaml"), "file not found")


# --------------------------------------------------------------------------- run


def test_run_invalid_spec_exits_2(tmp_path: Path) -> None:
    path = write(tmp_path, edited("m1: 2.0", "m1: -1"))
    assert_invalid(invoke("run", path), "robot.m1: must be > 0 (got -1)")


def test_run_calls_runner(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from twolink.experiment import runner

    calls = []

    def run_experiment(spec, out_dir, quiet=False, verbose=False, spec_path=None, overrides=()):  # noqa: ANN001, ANN202
        calls.append((spec, out_dir, quiet, verbose, overrides))
        failures = [] if spec.robot.m1 != 4 else ["advance = 0.1, expected >= 0.3"]
        summary = {"name": spec.name, "kind": spec.kind, "outcome": "hopped", "metrics": {},
                   "expectations": [{"message": m, "passed": False} for m in failures]}
        return runner.RunResult(out_dir, "hopped", summary, failures)  # the CLI reads it through twolink.api

    monkeypatch.setattr(runner, "run_experiment", run_experiment)
    path = write(tmp_path, VALID)
    result = invoke("-v", "run", path, "robot.m1=3", "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    (spec, out_dir, quiet, verbose, overrides), = calls
    assert spec.robot.m1 == 3.0 and out_dir == tmp_path / "out" and (quiet, verbose) == (False, True)
    assert overrides == ("robot.m1=3",)
    calls.clear()
    assert invoke("run", path).exit_code == 0
    assert calls[0][1] == Path("runs") / "hop"
    calls.clear()
    assert invoke("run", path, "robot.m1=3").exit_code == 0  # overrides: a directory of their own
    assert calls[0][1].parent == Path("runs") and calls[0][1].name.startswith("hop+")
    assert len(calls[0][1].name) == len("hop+") + 8
    quiet = invoke("-q", "run", path, "robot.m1=4")  # a failed expectation is printed even with -q
    assert quiet.exit_code == 1 and "expectation failed: advance" in quiet.stderr


def test_run_interrupted_before_the_runner_starts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from twolink.experiment import checks

    def interrupt(spec):  # noqa: ANN001, ANN202
        raise KeyboardInterrupt

    monkeypatch.setattr(checks, "check_buildable", interrupt)
    result = invoke("run", write(tmp_path, VALID))
    assert result.exit_code == 130 and "interrupted" in result.stderr and "Aborted" not in result.output
