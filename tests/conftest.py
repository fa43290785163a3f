"""Fixtures shared by the output tests."""

import pytest

from twolink.control.base import ZeroTorque
from twolink.model.parameters import RobotParameters
from twolink.model.state import make_state
from twolink.sim.hybrid import SimulationOptions, simulate


@pytest.fixture(scope="session")
def params() -> RobotParameters:
    return RobotParameters()


@pytest.fixture(scope="session")
def traj(params):
    """The passive drop: flies, touches down, slides (the slip reverses), falls; every column is exercised."""
    return simulate(params, ZeroTorque(), make_state(y=0.3, theta1=0.81, theta2=1.02), SimulationOptions(t_final=1.0))
