"""Hostile input through the command line: deep or huge YAML, unreadable scalars, tolerances the
arithmetic cannot honour, output grids beyond the memory bound, far-fetched suggestions.

Each case asserts the exit code, the one line that names file, key and problem, and that no
traceback is printed (issue 8, items 1, 3, 4 and 9).
"""

from __future__ import annotations

import os
import resource
import threading
from pathlib import Path

import pytest
from click.testing import CliRunner

from twolink.cli import main
from twolink.experiment.loader import load_spec
from twolink.experiment.spec import MAX_SAMPLES_LIMIT, MIN_RTOL
from twolink.experiment.yaml_reader import MAX_DEPTH, MAX_VALUES
from helpers import QUICK_DROP_SPEC

DROP = QUICK_DROP_SPEC


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_line(result, expected: str, code: int = 2) -> None:
    """Exit ``code``, exactly one stderr line, equal to (or starting with) ``expected``, no traceback."""
    assert result.exit_code == code, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(expected), lines[0]
    assert "Traceback" not in result.output and "Error:" not in result.stderr


def nested(n: int) -> str:
    return "[" * n + "]" * n


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- deep and large YAML


def test_500_nested_lists_are_one_clear_line(tmp_path: Path) -> None:
    spec = write(tmp_path / "deep.yaml", DROP + f"robot: {nested(500)}\n")
    one_line(invoke("validate", spec), f"{spec}: robot: nested more than {MAX_DEPTH} levels deep")


def test_deep_block_style_nesting_is_refused_too(tmp_path: Path) -> None:
    text = DROP + "".join(f"{'  ' * i}k{i}:\n" for i in range(400)) + "  " * 400 + "v: 1\n"
    spec = write(tmp_path / "deep.yaml", text)
    one_line(invoke("validate", spec), f"{spec}: k0.k1.k2.k3.k4.k5.k6.k7: nested more than {MAX_DEPTH}")


def test_validate_and_batch_of_a_directory_check_every_other_spec(tmp_path: Path) -> None:
    specs = tmp_path / "specs"
    specs.mkdir()
    write(specs / "a-deep.yaml", DROP.replace("name: drop", "name: deep") + f"robot: {nested(500)}\n")
    write(specs / "b-drop.yaml", DROP)
    write(specs / "c-bad.yaml", DROP.replace("name: drop", "name: bad") + "robot: {m1: -1}\n")
    result = invoke("validate", specs)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"OK {specs / 'b-drop.yaml'}" in result.stdout
    assert result.stderr.splitlines() == [
        f"{specs / 'a-deep.yaml'}: robot: nested more than {MAX_DEPTH} levels deep; a spec needs only "
        "a few levels (line 6, column 40)",
        f"{specs / 'c-bad.yaml'}: robot.m1: must be > 0 (got -1)",
    ]
    result = invoke("batch", specs, "--out-root", tmp_path / "reports")
    assert result.exit_code == 2 and "Traceback" not in result.output
    table = result.stdout
    assert "b-drop.yaml  passed" in table and table.count("invalid") >= 2
    assert (tmp_path / "reports" / "drop" / "summary.json").is_file()


def test_500_nested_lists_in_an_override(tmp_path: Path) -> None:
    spec = write(tmp_path / "drop.yaml", DROP)
    result = invoke("show", spec, f"robot={nested(500)}")
    one_line(result, f"<override>: override 'robot=[[[[")
    assert f"nested more than {MAX_DEPTH} levels deep" in result.stderr and len(result.stderr) < 300
    result = invoke("run", spec, f"robot={nested(500)}", "--out", tmp_path / "out")
    one_line(result, "<override>: override 'robot=[[[[")
    assert not (tmp_path / "out").exists()


def test_a_long_key_path_and_a_deep_value_together_are_refused(tmp_path: Path) -> None:
    spec = write(tmp_path / "drop.yaml", DROP)
    key = ".".join(["description"] + ["a"] * 20)
    result = invoke("show", spec, f"{key}={nested(20)}")
    one_line(result, f"{spec}: description.a.a.a.a.a.a.a: nested more than {MAX_DEPTH} levels deep")
    assert result.stderr.rstrip().endswith(f"(from override '{key}={nested(20)}')")
    one_line(invoke("show", spec, ".".join(["a"] * 40) + "=1"), "<override>: override 'a.a.a.a")


def test_a_recursive_alias_is_refused(tmp_path: Path) -> None:
    spec = write(tmp_path / "rec.yaml", DROP.replace("name: drop\n", "name: rec\n") + "description: &a [*a]\n")
    one_line(invoke("validate", spec), f"{spec}: description: contains itself (a recursive alias)")


def test_aliases_cannot_build_depth_the_text_does_not_show(tmp_path: Path) -> None:
    lines = [f"a0: &a0 {nested(20)}"] + [f"a{i}: &a{i} [[[[[[[[[[*a{i - 1}]]]]]]]]]]" for i in range(1, 5)]
    spec = write(tmp_path / "alias-deep.yaml", DROP + "\n".join(lines) + "\n")
    one_line(invoke("validate", spec), f"{spec}: a2: nested more than {MAX_DEPTH} levels deep once aliases are expanded")


def test_a_valid_spec_whose_aliases_expand_beyond_the_value_bound(tmp_path: Path) -> None:
    # Without the bound this is a valid sweep whose resolved form holds 10^7 values.
    text = DROP.replace("name: drop", "name: bomb") + "kind: sweep\nsweep:\n  parameter: description\n"
    text = text.replace("  parameter: description", "  parameter: robot.m1\n  values: &v [1, 2]")
    text += "expect:\n  - {metric: t_end, min: 0}\n"
    text += "x0: &x0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
    text += "".join(f"x{i}: &x{i} [{', '.join([f'*x{i - 1}'] * 10)}]\n" for i in range(1, 7))
    spec = write(tmp_path / "bomb.yaml", text)
    result = invoke("validate", spec)
    one_line(result, f"{spec}: x6: holds")
    assert f"a spec may hold at most {MAX_VALUES:,}" in result.stderr


def test_scalars_yaml_cannot_construct_are_problems_with_their_key(tmp_path: Path) -> None:
    spec = write(tmp_path / "date.yaml", DROP + "description: 2020-13-45\n")
    one_line(invoke("validate", spec),
             f"{spec}: description: cannot read the value '2020-13-45': month must be in 1..12 (line 6, column 14)")
    spec = write(tmp_path / "digits.yaml", DROP + f"robot: {{m1: {'9' * 5000}}}\n")
    result = invoke("validate", spec)
    one_line(result, f"{spec}: robot.m1: cannot read the value '999")
    assert len(result.stderr) < 300
    one_line(invoke("show", write(tmp_path / "drop.yaml", DROP), "description=2021-02-30"),
             "<override>: override 'description=2021-02-30': cannot read the value '2021-02-30': day is out of range")


def test_a_pipe_is_read_only_up_to_the_size_bound(tmp_path: Path) -> None:
    fifo = tmp_path / "spec.yaml"
    os.mkfifo(fifo)

    def feed() -> None:
        try:
            with open(fifo, "w") as f:
                for _ in range(2 << 10):  # 2 MiB of comments; st_size of a pipe is 0
                    f.write("#" * 1023 + "\n")
        except BrokenPipeError:
            pass

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()
    one_line(invoke("validate", fifo), f"{fifo}: file is larger than 1024 KiB; not a spec")
    writer.join(timeout=10)


def test_load_spec_refuses_deep_data_given_directly() -> None:
    from twolink.experiment.loader import SpecError, validate_mapping

    data = {"name": "x", "initial": {"equilibrium": True}, "controller": {"type": "hop"}}
    deep: list = []
    for _ in range(2000):
        deep = [deep]
    with pytest.raises(SpecError, match=f"robot: nested more than {MAX_DEPTH} levels deep"):
        validate_mapping({**data, "robot": deep})
    cyclic: list = []
    cyclic.append(cyclic)
    with pytest.raises(SpecError, match="description: contains itself"):
        validate_mapping({**data, "description": cyclic})


# --------------------------------------------------------------------------- tolerances


@pytest.mark.parametrize("override, expected", [
    ("simulation.rtol=1e-30", f"simulation.rtol: must be >= {MIN_RTOL:.3g} (got 1e-30): double precision cannot "
                              "honour a smaller relative tolerance"),
    ("simulation.rtol=1.5", "simulation.rtol: must be < 1 (got 1.5)"),
    ("simulation.atol=1e-100", "simulation.atol: must be >= 1e-20 (got 1e-100)"),
    ("simulation.atol=0", "simulation.atol: must be > 0 (got 0)"),
])
def test_tolerances_double_precision_cannot_honour_are_invalid(tmp_path: Path, override: str, expected: str) -> None:
    spec = write(tmp_path / "drop.yaml", DROP)
    one_line(invoke("show", spec, override), f"{spec}: {expected}")
    out = tmp_path / "out"
    one_line(invoke("run", spec, override, "--out", out), f"{spec}: {expected}")
    assert not out.exists()
    key, value = override.split("=")
    file_spec = write(tmp_path / "tol.yaml", DROP.replace("simulation: {t_final: 0.2}",
                                                          f"simulation: {{t_final: 0.2, {key.split('.')[1]}: {value}}}"))
    one_line(invoke("validate", file_spec), f"{file_spec}: {expected}")


def test_the_smallest_honourable_rtol_is_accepted(tmp_path: Path) -> None:
    spec = write(tmp_path / "drop.yaml", DROP)
    assert invoke("show", spec, f"simulation.rtol={MIN_RTOL!r}").exit_code == 0


# --------------------------------------------------------------------------- output samples


def test_t_final_1e9_is_refused_by_validate_saying_the_limit_and_the_remedy(tmp_path: Path) -> None:
    spec = write(tmp_path / "long.yaml", DROP.replace("t_final: 0.2", "t_final: 1e9"))
    one_line(invoke("validate", spec),
             f"{spec}: simulation: t_final × sample_rate = 1e+09 s × 200 Hz asks for 2e+11 output samples, "
             "more than max_samples = 100000; lower t_final or sample_rate, or raise simulation.max_samples "
             f"(at most {MAX_SAMPLES_LIMIT}")


@pytest.mark.parametrize("overrides", [
    ["simulation.t_final=1e9"],
    ["simulation.t_final=1e7"],
    ["simulation.sample_rate=1e6", "simulation.t_final=100"],
])
@pytest.mark.timeout(20)  # a hang guard: 1e7 s used to be simulated (24 GB)
def test_run_refuses_an_output_grid_beyond_the_bound_at_once(tmp_path: Path, overrides: list[str],
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    import twolink.sim.hybrid as hybrid

    phases = []
    for name in ("_reference_phase", "_compiled_phase"):
        real = getattr(hybrid, name)
        monkeypatch.setattr(hybrid, name, lambda *a, _real=real, **k: phases.append(1) or _real(*a, **k))
    spec = write(tmp_path / "drop.yaml", DROP)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    result = invoke("run", spec, *overrides, "--out", tmp_path / "out")
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert phases == []  # refused before anything is simulated
    one_line(result, f"{spec}: simulation: t_final × sample_rate = ")
    assert "raise simulation.max_samples" in result.stderr and "(from override" in result.stderr
    assert grown_kib < 200_000  # nothing was allocated for the grid (1e9 s at 200 Hz: 1.6 TB)
    assert not (tmp_path / "out").exists()


def test_max_samples_can_be_raised_up_to_its_own_bound(tmp_path: Path) -> None:
    spec = write(tmp_path / "drop.yaml", DROP)
    ok = invoke("show", spec, "simulation.t_final=1000", "simulation.max_samples=250000")
    assert ok.exit_code == 0 and "max_samples: 250000" in ok.stdout
    one_line(invoke("show", spec, "simulation.max_samples=1000000"),
             f"{spec}: simulation.max_samples: must be <= {MAX_SAMPLES_LIMIT} (got 1000000)")
    one_line(invoke("show", spec, "simulation.t_final=2000", f"simulation.max_samples={MAX_SAMPLES_LIMIT}"),
             f"{spec}: simulation: t_final × sample_rate = 2000 s × 200 Hz asks for 4e+05 output samples")


def test_work_budget_keys_are_validated_and_shown(tmp_path: Path) -> None:
    spec = write(tmp_path / "drop.yaml", DROP)
    shown = invoke("show", spec, "simulation.max_wall_time=30")
    assert shown.exit_code == 0
    assert "max_rhs_evals: 2000000" in shown.stdout and "max_wall_time: 30.0" in shown.stdout
    assert load_spec(spec).simulation.max_wall_time is None
    one_line(invoke("show", spec, "simulation.max_rhs_evals=0"), f"{spec}: simulation.max_rhs_evals: must be >= 1 (got 0)")
    one_line(invoke("show", spec, "simulation.max_wall_time=-1"), f"{spec}: simulation.max_wall_time: must be > 0 (got -1)")
    one_line(invoke("show", spec, "simulation.max_rhs_evals=1e12"), f"{spec}: simulation.max_rhs_evals: must be")


# --------------------------------------------------------------------------- suggestions


def test_an_unknown_key_suggests_only_a_close_match(tmp_path: Path) -> None:
    spec = write(tmp_path / "foo.yaml", DROP + "foo: 1\n")
    result = invoke("validate", spec)
    one_line(result, f"{spec}: foo: unknown key; valid keys: name, description, kind, robot, initial,")
    assert "did you mean" not in result.stderr
    spec = write(tmp_path / "typo.yaml", DROP + "robot: {mu: 0.3, m1: 2}\n")
    one_line(invoke("validate", spec), f"{spec}: robot.mu: unknown key; did you mean 'mu_s'?")
    spec = write(tmp_path / "typo2.yaml", DROP.replace("t_final", "tfinal"))
    one_line(invoke("validate", spec), f"{spec}: simulation.tfinal: unknown key; did you mean 't_final'?")


def test_the_documented_simulation_keys_and_defaults_are_the_spec_s() -> None:
    import yaml

    from twolink.experiment.spec import SimulationSpec

    doc = (Path(__file__).parent.parent / "docs" / "spec-format.md").read_text(encoding="utf-8")
    block = doc.split("```yaml\n", 1)[1].split("```", 1)[0]
    assert yaml.safe_load(block)["simulation"] == SimulationSpec().model_dump()


@pytest.mark.parametrize("override, expected", [
    ("robot.l1=1e300", "robot.l1: must be <= 1000 (got '1e300')"),
    ("robot.m2=1e-300", "robot.m2: must be >= 1e-06 (got '1e-300')"),
    ("controller.poles=[-1e300,-5,-5,-5]", "controller.poles[0]: must be >= -1e+06 (got '-1e300')"),
    ("controller.torque_limit=1e300", "controller.torque_limit: must be <= 1e+09 (got '1e300')"),
])
def test_magnitudes_that_would_overflow_the_model_are_invalid(tmp_path: Path, override: str, expected: str) -> None:
    hop = Path(__file__).parent.parent / "experiments" / "hop.yaml"
    one_line(invoke("show", hop, override), f"{hop}: {expected} (from override '{override}')")


def test_validate_of_a_directory_goes_on_past_an_extreme_spec_and_a_failing_check(tmp_path, monkeypatch) -> None:
    import twolink.experiment.checks as checks

    specs = tmp_path / "specs"
    specs.mkdir()
    write(specs / "a-long.yaml", DROP.replace("name: drop", "name: long") + "robot: {l1: 1.0e+300}\n")
    write(specs / "b-drop.yaml", DROP)
    write(specs / "c-drop.yaml", DROP.replace("name: drop", "name: other"))
    real = checks.check_buildable

    def check(spec, *args, **kwargs):
        if spec.name == "drop":
            raise ZeroDivisionError("float division by zero")  # stands for a bug met by one spec
        return real(spec, *args, **kwargs)

    monkeypatch.setattr(checks, "check_buildable", check)
    result = invoke("validate", specs)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert result.stderr.splitlines() == [
        f"{specs / 'a-long.yaml'}: robot.l1: must be <= 1000 (got 1e+300)",
        f"{specs / 'b-drop.yaml'}: cannot be checked: ZeroDivisionError: float division by zero",
    ]
    assert result.stdout.splitlines() == [f"OK {specs / 'c-drop.yaml'}"]
