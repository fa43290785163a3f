"""From a validated spec to the objects the simulator needs: parameters, controller, state, options.

This is the only place where spec models are turned into model and controller objects.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from ..control.base import ConstantTorque, Controller, ZeroTorque
from ..control.tracker import ComputedTorque
from ..control.hop import HopController
from ..control.stance import RegulatorDesign, StanceRegulator, design_regulator
from ..control.zero_dynamics import Equilibrium, Orbit, OrbitError, equilibrium, make_orbit
from ..model.kinematics import heights
from ..model.parameters import RobotParameters
from .spec import ExperimentSpec, HopControllerSpec, RegulatorControllerSpec, SimulationSpec

if TYPE_CHECKING:
    from ..sim.hybrid import SimulationOptions


class BuildError(ValueError):
    """The spec is valid but describes something that cannot be built (e.g. no such orbit).

    ``key`` is the dotted spec key at fault.
    """

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


@dataclass
class Setup:
    """Everything one simulation run needs, built from a spec."""

    params: RobotParameters
    controller: Controller
    initial_state: np.ndarray
    simulation: SimulationSpec
    equilibrium: Equilibrium | None = None
    orbit: Orbit | None = None
    design: RegulatorDesign | None = None

    @cached_property
    def options(self) -> SimulationOptions:
        """The simulator's options from the spec's ``simulation`` section (`simulation_options`)."""
        return simulation_options(self.simulation)


def simulation_options(s: SimulationSpec) -> SimulationOptions:
    """``simulation:`` as the simulator's options; the work budget (``max_rhs_evals``,
    ``max_wall_time``) is passed on when the simulator has it.

    The simulator (scipy, compiled kernels) is imported here, when a run needs it, so that
    building a spec to check it (``twolink validate``, ``show``) does not load it.
    """
    from ..sim.hybrid import SimulationOptions

    names = {f.name for f in fields(SimulationOptions)}
    budget = {k: getattr(s, k) for k in ("max_rhs_evals", "max_wall_time") if k in names}
    return SimulationOptions(
        t_final=s.t_final, rtol=s.rtol, atol=s.atol,
        max_step=np.inf if s.max_step is None else s.max_step,
        sample_rate=s.sample_rate, method=s.method, **budget,
    )


def build_orbit(p: RobotParameters, c: RegulatorControllerSpec) -> tuple[Equilibrium, Orbit]:
    """Equilibrium and orbit of a regulator/hop controller spec."""
    try:
        eq = equilibrium(p, c.phi)
    except OrbitError as err:
        raise BuildError("controller.phi", str(err)) from None
    _, yj, yt = heights(p, eq.state())
    if min(yj, yt) < 0.0:
        raise BuildError(
            "controller.phi",
            f"the standing equilibrium of phi = {c.phi:.4g} rad puts a mass below the ground "
            f"(joint {yj:.3g} m, tip {yt:.3g} m)",
        )
    try:
        return eq, make_orbit(p, c.phi, c.orbit.amplitude, c.orbit.phase, c.orbit.allow_under_ground)
    except OrbitError as err:
        hint = (
            "; set controller.orbit.allow_under_ground: true if the robot is meant to leave the "
            "orbit (take off) before it gets there" if "under the ground" in str(err) else ""
        )
        raise BuildError("controller.orbit.amplitude", f"{err}{hint}") from None


def build_controller(
    p: RobotParameters, c
) -> tuple[Controller, Equilibrium | None, Orbit | None, RegulatorDesign | None]:
    """The controller of a spec's ``controller`` section."""
    if c.type == "zero":
        return ZeroTorque(), None, None, None
    if c.type == "constant":
        return ConstantTorque(c.torque), None, None, None
    eq, orbit = build_orbit(p, c)
    try:
        design = design_regulator(p, eq, c.poles)
    except np.linalg.LinAlgError as err:
        raise BuildError("controller.poles", f"cannot place the poles: {err}") from None
    kw = dict(torque_limit=c.torque_limit, singular_tol=c.singular_tol)
    excite = StanceRegulator(p, design, orbit, **kw)
    if isinstance(c, HopControllerSpec):
        recover = StanceRegulator(p, design, eq, **kw)
        tracker = ComputedTorque(c.flight.alpha1, c.flight.alpha2, c.torque_limit)
        gait = {} if c.gait is None else dict(hops=c.gait.hops, gait=c.gait.mode, rest_time=c.gait.rest_time,
                                              rejoin=c.gait.rejoin)
        return HopController(
            excite, recover, tracker, c.flight.n_max, c.flight.coefficients, c.flight.min_clearance,
            recovery_time=c.recovery_time, excitation_time=c.excitation_time, **gait,
        ), eq, orbit, design
    return excite, eq, orbit, design


def build(spec: ExperimentSpec) -> Setup:
    """Parameters, controller, initial state and integration options of a ``simulate`` spec."""
    p = spec.robot.to_parameters()
    controller, eq, orbit, design = build_controller(p, spec.controller)
    if spec.initial.preset:
        if eq is None or orbit is None:
            raise BuildError("initial", "equilibrium/on_orbit need a controller with phi (regulator or hop)")
        state = eq.state(spec.initial.x) if spec.initial.equilibrium else orbit.full_state(0.0, spec.initial.x)
        if spec.initial.equilibrium:
            state[4:8] = [spec.initial.dx, spec.initial.dy, spec.initial.dtheta1, spec.initial.dtheta2]
        state[1] = spec.initial.y
    else:
        state = spec.initial.state()
    _, yj, yt = heights(p, state)
    if min(yj, yt) < 0.0:
        where = "controller.phi" if spec.initial.equilibrium else "initial"
        what = "the standing equilibrium of this phi puts" if spec.initial.equilibrium else "the start puts"
        raise BuildError(where, f"{what} a mass below the ground (joint {yj:.3g} m, tip {yt:.3g} m)")
    return Setup(p, controller, state, spec.simulation, eq, orbit, design)
