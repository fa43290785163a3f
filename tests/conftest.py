"""Fixtures shared by the output tests."""

import signal

import pytest

from twolink.control.base import ZeroTorque
from twolink.model.parameters import RobotParameters
from twolink.model.state import make_state
from twolink.sim.hybrid import SimulationOptions, simulate


def pytest_configure(config):
    """Let SIGINT interrupt again where the suite was started with it ignored.

    Tests send SIGINT to this process and to the runs they start, and check that it stops them
    cleanly. A shell that starts a command in the background without job control (``cmd &`` in
    a script, some CI runners) has SIGINT ignored, and an ignored signal stays ignored in every
    process started from it; a handled one is reset to the default in them.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session", autouse=True)
def _compiled_code_ready():
    """Compile or load the numba kernels once, before tests start subprocesses that need them.

    Otherwise, after a source change, every CLI subprocess compiles them itself, and a test
    that interrupts one mid-compile sees llvmlite's ignored-exception traceback.
    """
    from twolink.control.laws import warm_up

    warm_up()


@pytest.fixture(scope="session")
def params() -> RobotParameters:
    return RobotParameters()


@pytest.fixture(scope="session")
def traj(params):
    """The passive drop: flies, touches down, slides (the slip reverses), falls; every column is exercised."""
    return simulate(params, ZeroTorque(), make_state(y=0.3, theta1=0.81, theta2=1.02), SimulationOptions(t_final=1.0))
