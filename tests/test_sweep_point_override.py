"""A sweep point's override reads back as the value swept (it is recorded and replayed as ``--point``'s)."""

from __future__ import annotations

import pytest

from twolink.experiment.kinds.sweep import point_override
from twolink.experiment.loader import validate_mapping
from twolink.experiment.overrides import parse_override


@pytest.mark.parametrize("values", [[1e-06, 1e-07], [2.5e-05, 0.001]])
def test_a_point_override_parses_back_as_the_swept_float(values: list[float]) -> None:
    spec = validate_mapping({
        "name": "tolerances", "kind": "sweep", "initial": {"y": 0.1, "theta1": 0.81, "theta2": 1.02},
        "controller": {"type": "zero"}, "simulation": {"t_final": 0.2},
        "sweep": {"parameter": "simulation.rtol", "values": values},
    }, "<spec>")
    for i, value in enumerate(values):
        key, parsed = parse_override(point_override(spec, i))
        assert key == "simulation.rtol"
        assert isinstance(parsed, float) and parsed == value  # json.dumps wrote 1e-06, which YAML reads as a str
