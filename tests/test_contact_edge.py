"""Edge cases of the contact-mode decision."""

import dataclasses

import numpy as np
import pytest

from twolink.model.contact import consistent_ground_mode, stance_dynamics
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode


def test_cone_boundary_with_equal_friction_coefficients_slides():
    """With mu_d = mu_s the slip acceleration at the cone boundary is zero up to rounding.

    The decision must still pick the slide opposite to the unbalanced force instead of
    rejecting it on a 1e-14 acceleration of the wrong sign (which used to chatter).
    """
    p0 = RobotParameters()
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(200):
        state = np.array([0, 0, rng.uniform(0.5, 1.2), rng.uniform(0.3, 1.5), 0, 0,
                          rng.normal(0, 2), rng.normal(0, 2)])
        u = rng.normal(0, 20)
        fx, fy = stance_dynamics(p0, state, u)[1]
        if fy <= 1.0 or abs(fx) < 1e-3:
            continue
        mu = abs(fx) / fy
        p = dataclasses.replace(p0, mu_s=mu, mu_d=mu)
        mode, direction = consistent_ground_mode(p, state, u, allow_stance=False)
        assert mode is Mode.SLIDE
        assert direction == (-1 if fx > 0 else 1)
        checked += 1
    assert checked > 50


def test_flight_joint_response_is_the_affine_part_of_the_flight_dynamics():
    from twolink.model.contact import flight_dynamics, flight_joint_response

    p = RobotParameters()
    rng = np.random.default_rng(5)
    for _ in range(20):
        state = np.r_[rng.normal(size=2), rng.uniform(-3, 3, 2), rng.normal(size=4) * 3]
        f, g = flight_joint_response(p, state)
        for u in (-40.0, 0.0, 17.0):
            assert flight_dynamics(p, state, u)[0][7] == pytest.approx(f + g * u, rel=1e-12, abs=1e-9)
