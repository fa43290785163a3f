"""Spec models and loader: angles, expectations, overrides, hashing, sweeps."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pydantic import ValidationError

from twolink.experiment.loader import (
    OverrideError,
    SpecError,
    apply_override,
    dump_resolved_yaml,
    load_spec,
    parse_override,
    validate_mapping,
)
from twolink.experiment.kinds.sweep import sweep_points
from twolink.experiment.spec import (
    Expectation,
    ExperimentSpec,
    HopControllerSpec,
    RobotSpec,
    parse_angle,
)
from twolink.model.kinematics import heights
from twolink.model.parameters import RobotParameters

REPO = Path(__file__).resolve().parents[1]


def minimal(**extra: object) -> dict:
    data: dict = {
        "name": "t",
        "initial": {"theta1": 0.81, "theta2": 1.02},
        "controller": {"type": "zero"},
    }
    data.update(extra)
    return data


def problems(data: dict, overrides: tuple[str, ...] = ()) -> list[str]:
    with pytest.raises(SpecError) as info:
        validate_mapping(data, "s.yaml", overrides)
    return [str(p) for p in info.value.problems]


# --------------------------------------------------------------------------- angles


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (0.81, 0.81),
        (2, 2.0),
        ("pi", math.pi),
        ("pi - 0.5", math.pi - 0.5),
        ("-2*pi/3", -2 * math.pi / 3),
        ("(pi/2)**2", (math.pi / 2) ** 2),
        ("+1.5e-1", 0.15),
    ],
)
def test_angle_expressions(text: object, expected: float) -> None:
    assert parse_angle(text) == pytest.approx(expected, rel=1e-15)


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os')",
        "__import__('os').system('true')",
        "pi.real",
        "abs(-1)",
        "x",
        "[1]",
        "1 if 1 else 2",
        "lambda: 1",
        "1 // 2",
        "1 % 2",
        "True",
        "1/0",
        "10**10**10",
        "(-8)**(1/3)",
        "",
        "1j",
        "pi +",
    ],
)
def test_angle_expressions_rejected(text: str) -> None:
    with pytest.raises(ValueError, match="angle"):
        parse_angle(text)


def test_angle_rejects_bool_and_other_types() -> None:
    for value in (True, None, [1.0], {"a": 1}):
        with pytest.raises(ValueError):
            parse_angle(value)


def test_angle_fields_use_expressions() -> None:
    spec = validate_mapping(minimal(
        initial={"theta1": "pi/4", "theta2": "pi - 0.5"},
        controller={"type": "hop", "phi": "pi - 0.5", "orbit": {"phase": "-pi/2"}},
    ))
    assert spec.initial.theta1 == pytest.approx(math.pi / 4)
    assert spec.controller.phi == pytest.approx(math.pi - 0.5)
    assert spec.controller.orbit.phase == pytest.approx(-math.pi / 2)
    assert isinstance(spec.resolved_dict()["initial"]["theta2"], float)


def test_import_in_angle_field_is_a_problem() -> None:
    msgs = problems(minimal(initial={"theta1": "__import__('os')", "theta2": 1.0}))
    assert len(msgs) == 1
    assert msgs[0].startswith("s.yaml: initial.theta1: invalid angle expression")


# --------------------------------------------------------------------------- models


def test_defaults_are_the_paper_values() -> None:
    spec = validate_mapping(minimal(controller={"type": "hop"}))
    assert spec.robot.to_parameters() == RobotParameters()
    assert isinstance(spec.controller, HopControllerSpec)
    assert spec.controller.phi == pytest.approx(math.pi - 0.5)
    assert spec.controller.poles == [-5.0] * 4
    assert spec.kind == "simulate" and spec.analysis is None and spec.expect == []


def test_models_are_frozen_and_forbid_extra() -> None:
    spec = validate_mapping(minimal())
    with pytest.raises(ValidationError):
        spec.robot.m1 = 3.0  # type: ignore[misc]
    with pytest.raises(ValidationError):
        RobotSpec(mass1=1.0)  # type: ignore[call-arg]


def test_to_parameters() -> None:
    p = RobotSpec(m1=1.0, l2=0.6, mu_s=0.7, mu_d=0.7).to_parameters()
    assert isinstance(p, RobotParameters)
    assert (p.m1, p.l2, p.mu_s, p.mu_d) == (1.0, 0.6, 0.7, 0.7)


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        (minimal(robot={"l1": 0}), "robot.l1: must be > 0 (got 0)"),
        (minimal(robot={"g": -9.8}), "robot.g: must be > 0 (got -9.8)"),
        (minimal(robot={"mu_s": -0.1, "mu_d": 0}), "robot.mu_s: must be >= 0 (got -0.1)"),
        (minimal(robot={"m1": True}), "robot.m1: must be a number, not a boolean"),
        (minimal(robot={"m1": float("inf")}), "robot.m1: must be a finite number"),
        (minimal(simulation={"rtol": 0}), "simulation.rtol: must be > 0 (got 0)"),
        (minimal(simulation={"sample_rate": -1}), "simulation.sample_rate: must be > 0"),
        (minimal(simulation={"max_step": 0}), "simulation.max_step: must be > 0"),
        (minimal(controller={"type": "regulator", "poles": [-1, -2, 0, -3]}),
         "controller.poles[2]: must be < 0 (got 0)"),
        (minimal(controller={"type": "regulator", "poles": [-1, -2, -3]}),
         "controller.poles: must be exactly 4 poles (got 3)"),
        (minimal(controller={"type": "regulator", "orbit": {"amplitude": "pi"}}),
         "controller.orbit.amplitude: must be in [0, pi)"),
        (minimal(controller={"type": "regulator", "orbit": {"amplitude": -0.1}}),
         "controller.orbit.amplitude: must be in [0, pi)"),
        (minimal(controller={"type": "regulator", "torque_limit": 0}),
         "controller.torque_limit: must be > 0"),
        (minimal(controller={"type": "hop", "flight": {"n_max": 0}}),
         "controller.flight.n_max: must be >= 1 (got 0)"),
        (minimal(controller={"type": "hop", "flight": {"alpha2": -25}}),
         "controller.flight.alpha2: must be > 0"),
        (minimal(controller={"type": "hop", "flight": {"n_max": 1.5}}),
         "controller.flight.n_max: must be an integer"),
        (minimal(controller={"type": "regulator", "flight": {}}),
         "controller.flight: unknown key for controller type 'regulator'; it belongs to type 'hop'"),
        (minimal(controller={"type": "pid"}), "controller.type: must be one of"),
        (minimal(controller={"torque": 1}), "controller.type: required key missing"),
        (minimal(initial={"theta1": 0.81}), "initial.theta2: required unless equilibrium: true"),
        (minimal(initial={"equilibrium": True}),
         "initial.equilibrium: needs a controller with phi (regulator or hop), not 'zero'"),
        (minimal(initial={"equilibrium": "yes"}), "initial.equilibrium: must be true or false"),
        (minimal(initial={"y": -0.01, "theta1": 0.81, "theta2": 1.02}),
         "initial.y: must be >= 0 (got -0.01)"),
        (minimal(name="two words"), "name: must contain only letters, digits"),
        (minimal(kind="orbit_forces"), "analysis: required for kind: orbit_forces"),
        (minimal(kind="orbit_forces", analysis={}),
         "controller.type: kind: orbit_forces needs a regulator or hop controller"),
        (minimal(analysis={}), "analysis: only used with kind: orbit_forces"),
        (minimal(kind="sweep"), "sweep: required for kind: sweep"),
        (minimal(kind="sweep", sweep={"parameter": "robot.mass1", "values": [1]}),
         "sweep.parameter: 'robot.mass1' is not a spec key"),
        (minimal(kind="sweep", sweep={"parameter": "kind", "values": ["sweep"]}),
         "sweep.parameter: cannot sweep 'kind'"),
        (minimal(kind="sweep", sweep={"parameter": "robot.m1", "values": []}),
         "sweep.values: must have at least 1 item"),
        (minimal(sweep={"parameter": "robot.m1", "values": [1]}),
         "sweep: only used with kind: sweep"),
        (minimal(outputs={"frame_spacing": 0}), "outputs.frame_spacing: must be > 0"),
        (minimal(expect=[{"metric": "n"}]), "expect[0]: needs one of equals"),
        (minimal(expect=[{"metric": "n", "approx": 1}]),
         "expect[0].tol: approx and tol must be given together"),
        (minimal(expect=[{"metric": "n", "equals": 1, "max": 2}]),
         "expect[0]: use only one of"),
        (minimal(expect=[{"metric": "n", "min": 2, "max": 1}]),
         "expect[0].max: must be >= min"),
        (minimal(expect=[{"metric": "n", "approx": 1, "tol": 0}]),
         "expect[0].tol: must be > 0"),
        (minimal(expect={"metric": "n"}), "expect: must be a list"),
        ({**minimal(), 3: 4}, "keys must be strings"),
    ],
)
def test_validation_messages(data: dict, fragment: str) -> None:
    msgs = problems(data)
    assert any(fragment in m for m in msgs), msgs


def test_all_problems_reported_together() -> None:
    msgs = problems(minimal(robot={"m1": -1, "l2": 0}, simulation={"t_final": 0}))
    assert msgs == [
        "s.yaml: robot.m1: must be > 0 (got -1)",
        "s.yaml: robot.l2: must be > 0 (got 0)",
        "s.yaml: simulation.t_final: must be > 0 (got 0)",
    ]


def test_missing_required_top_level_keys() -> None:
    msgs = problems({"name": "t"})
    assert "s.yaml: initial: required key missing" in msgs
    assert "s.yaml: controller: required key missing" in msgs


def test_mass_below_ground_uses_kinematics() -> None:
    # theta1 = pi: link 1 points straight down from the foot.
    data = minimal(initial={"y": 0.2, "theta1": "pi", "theta2": "pi/2"})
    q = [0.0, 0.2, math.pi, math.pi / 2]
    _, joint, _ = heights(RobotParameters(), q)
    assert joint < 0
    msgs = problems(data)
    assert any("initial: joint (m2) starts below the ground" in m for m in msgs), msgs
    # Raised high enough, the same configuration is fine.
    validate_mapping(minimal(initial={"y": 1.5, "theta1": "pi", "theta2": "pi/2"}))


def test_equilibrium_start() -> None:
    spec = validate_mapping(minimal(initial={"equilibrium": True}, controller={"type": "regulator"}))
    assert spec.initial.theta1 is None and spec.initial.state() is None
    msgs = problems(minimal(initial={"equilibrium": True, "theta1": 0.3, "theta2": 1.0},
                            controller={"type": "hop"}))
    assert "s.yaml: initial.theta1: must not be given with equilibrium: true" in msgs
    assert "s.yaml: initial.theta2: must not be given with equilibrium: true" in msgs


def test_orbit_forces_and_sweep_specs() -> None:
    spec = validate_mapping(minimal(kind="orbit_forces", analysis={"amplitudes": ["pi/20", 0.35]},
                                    controller={"type": "regulator"}))
    assert spec.analysis is not None
    assert spec.analysis.amplitudes[0] == pytest.approx(math.pi / 20)
    assert spec.analysis.scan.steps == 100
    spec = validate_mapping(minimal(kind="sweep", controller={"type": "regulator"},
                                    sweep={"parameter": "controller.orbit.amplitude",
                                           "values": [0.2, "pi/10"]}))
    points = sweep_points(spec)
    assert [p.controller.orbit.amplitude for p in points] == pytest.approx([0.2, math.pi / 10])
    assert all(p.kind == "simulate" and p.sweep is None for p in points)


def test_sweep_values_are_validated() -> None:
    msgs = problems(minimal(kind="sweep", sweep={"parameter": "robot.m1", "values": [1, -1]}))
    assert msgs == ["s.yaml: sweep.values[1]: with robot.m1 = -1: robot.m1: must be > 0 (got -1)"]


# --------------------------------------------------------------------------- expectations


def test_expectation_checks() -> None:
    eq = Expectation(metric="outcome", equals="hopped")
    assert eq.check("hopped") is None
    assert eq.check("slid") == "outcome = 'slid', expected 'hopped'"
    assert eq.check(None) is not None and "outcome" in eq.check(None)

    ap = Expectation(metric="advance", approx=0.4, tol=0.1)
    assert ap.check(0.45) is None
    message = ap.check(0.62)
    assert message is not None
    assert "advance" in message and "0.62" in message and "0.4" in message and "0.1" in message
    assert ap.check("far") == "advance = 'far' is not a number"

    rng = Expectation(metric="n", min=1, max=1)
    assert rng.check(1) is None
    assert rng.check(2) == "n = 2, expected <= 1"
    assert rng.check(0) == "n = 0, expected >= 1"
    assert Expectation(metric="e", max=0.05).check(float("nan")) is not None


def test_expectation_equals_number_and_bool() -> None:
    assert Expectation(metric="n", equals=1).check(1.0) is None
    assert Expectation(metric="n", equals=1).check("1") is not None
    assert Expectation(metric="ok", equals=True).check(True) is None


# --------------------------------------------------------------------------- overrides


def test_parse_override() -> None:
    assert parse_override("robot.m1=3") == ("robot.m1", 3)
    assert parse_override("controller.poles=[-4,-4,-4,-4]") == ("controller.poles", [-4, -4, -4, -4])
    assert parse_override("controller.phi=pi - 0.5") == ("controller.phi", "pi - 0.5")
    assert parse_override("description=a=b") == ("description", "a=b")
    assert parse_override("simulation.max_step=null") == ("simulation.max_step", None)
    for bad in ("robot.m1", "=3", "robot..m1=3", "robot.m1=[1"):
        with pytest.raises(OverrideError):
            parse_override(bad)


def test_apply_override_copies() -> None:
    raw = {"robot": {"m1": 2}, "controller": {"type": "regulator", "poles": [-1, -2, -3, -4]}}
    out = apply_override(raw, "robot.m1", 3)
    out = apply_override(out, "analysis.scan.steps", 10)
    out = apply_override(out, "controller.poles.0", -9)
    assert out["robot"]["m1"] == 3 and raw["robot"]["m1"] == 2
    assert out["analysis"] == {"scan": {"steps": 10}}
    assert out["controller"]["poles"] == [-9, -2, -3, -4] and raw["controller"]["poles"][0] == -1
    with pytest.raises(OverrideError):
        apply_override(raw, "robot.m1.x", 1)
    with pytest.raises(OverrideError):
        apply_override(raw, "controller.poles.7", 1)


def test_overrides_validated_like_the_file() -> None:
    spec = validate_mapping(minimal(), "s.yaml",
                            ["controller.type=regulator", "controller.poles=[-4,-4,-4,-4]",
                             "robot.m1=3", "controller.orbit.amplitude=pi/8"])
    assert spec.controller.poles == [-4.0] * 4
    assert spec.robot.m1 == 3.0
    assert spec.controller.orbit.amplitude == pytest.approx(math.pi / 8)
    msgs = problems(minimal(), ("robot.m1=-1",))
    assert msgs == ["s.yaml: robot.m1: must be > 0 (got -1) (from override 'robot.m1=-1')"]


# --------------------------------------------------------------------------- hashing, dumping


def test_resolved_dict_and_hash_are_stable() -> None:
    a = validate_mapping(minimal(controller={"type": "hop", "phi": "pi - 0.5"}))
    b = validate_mapping(minimal(controller={"type": "hop", "phi": math.pi - 0.5, "poles": [-5] * 4}))
    assert a.resolved_dict() == b.resolved_dict()
    assert a.spec_hash() == b.spec_hash()
    assert len(a.spec_hash()) == 64
    c = validate_mapping(minimal(controller={"type": "hop", "phi": 2.6}))
    assert c.spec_hash() != a.spec_hash()


def test_dump_round_trip(tmp_path: Path) -> None:
    spec = validate_mapping(minimal(
        controller={"type": "hop", "torque_limit": 50},
        expect=[{"metric": "outcome", "equals": "hopped"}, {"metric": "n", "min": 1}],
    ))
    path = tmp_path / "resolved.yaml"
    path.write_text(dump_resolved_yaml(spec))
    again = load_spec(path)
    assert again == spec
    assert again.spec_hash() == spec.spec_hash()


def test_example_drop_spec() -> None:
    spec = load_spec(REPO / "experiments" / "drop.yaml")
    assert spec.name == "drop" and spec.controller.type == "zero"
    assert (spec.initial.y, spec.initial.theta1, spec.initial.theta2) == (0.3, 0.81, 1.02)
    assert spec.simulation.t_final == 1.0


def test_spec_is_hashable_json() -> None:
    import json

    spec = ExperimentSpec.model_validate(minimal())
    json.dumps(spec.resolved_dict(), allow_nan=False)
