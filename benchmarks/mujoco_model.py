"""An MJCF model of the two-link robot generated from `RobotParameters`, for benchmarks and cross-checks.

Not part of twolink (``mujoco`` is the optional extra ``bench``); imported by
``benchmarks/run.py`` and ``tests/test_mujoco.py``.

Paper (x, y) is MuJoCo (x, z). The free model has ``slide`` joints along +x and +z for the
foot, a ``hinge`` for theta1 and a child body with a ``hinge`` for theta2, both about
(0, -1, 0) (a rotation by +a about -y takes local +z to (-sin a, cos a), theta1's sense).
Link 1 carries the joint mass at local (0, 0, l1); link 2 has its origin at the joint and the
tip mass at local (0, 0, -l2), so the theta2 hinge reads the interior angle and
``qpos = (x, y, theta1, theta2)`` equals the state's positions (the pinned model drops the two
slides: ``qpos = (theta1, theta2)``). A motor with gear 1 on theta2 applies u [N m].

The masses are points: MuJoCo needs a positive body inertia, so each has ``diaginertia`` 1e-10
kg m^2, which limits agreement with the closed-form model to about 1e-8. There are no geoms,
hence no MuJoCo contacts: the pinned model is the stance mode, the free model the flight mode.
"""

from __future__ import annotations

import numpy as np

from twolink.model.parameters import RobotParameters

#: Inertia given to each point mass [kg m^2] (MuJoCo needs I > 0).
POINT_INERTIA = 1e-10


def mjcf(p: RobotParameters, pinned: bool = False, integrator: str = "RK4", timestep: float = 1e-4) -> str:
    """The MJCF text of the robot: free foot (x, y, theta1, theta2) or pinned foot (theta1, theta2)."""
    inertia = f'diaginertia="{POINT_INERTIA:g} {POINT_INERTIA:g} {POINT_INERTIA:g}"'
    slides = "" if pinned else (
        '<joint name="x" type="slide" axis="1 0 0"/>\n'
        '      <joint name="y" type="slide" axis="0 0 1"/>\n'
    )
    return f"""<mujoco model="twolink{'-pinned' if pinned else ''}">
  <option timestep="{timestep!r}" integrator="{integrator}" gravity="0 0 {-p.g!r}"/>
  <worldbody>
    <body name="foot">
      {slides}<inertial pos="0 0 0" mass="{p.m1!r}" {inertia}/>
      <body name="link1">
        <joint name="theta1" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 {p.l1!r}" mass="{p.m2!r}" {inertia}/>
        <body name="link2" pos="0 0 {p.l1!r}">
          <joint name="theta2" type="hinge" axis="0 -1 0"/>
          <inertial pos="0 0 {-p.l2!r}" mass="{p.m3!r}" {inertia}/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="u" joint="theta2" gear="1"/>
  </actuator>
</mujoco>
"""


def load(p: RobotParameters, pinned: bool = False, integrator: str = "RK4", timestep: float = 1e-4):
    """(MjModel, MjData) of `mjcf`."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(mjcf(p, pinned, integrator, timestep))
    return model, mujoco.MjData(model)


def set_state(model, data, state: np.ndarray) -> None:
    """Put a twolink state (x, y, theta1, theta2, and their rates) into ``data`` (pinned: the angles only)."""
    import mujoco

    state = np.asarray(state, dtype=float)
    if model.nq == 2:
        data.qpos[:], data.qvel[:] = state[2:4], state[6:8]
    else:
        data.qpos[:], data.qvel[:] = state[0:4], state[4:8]
    mujoco.mj_forward(model, data)


def get_state(model, data) -> np.ndarray:
    """The twolink state of ``data`` (pinned: the foot at the origin, at rest)."""
    state = np.zeros(8)
    if model.nq == 2:
        state[2:4], state[6:8] = data.qpos, data.qvel
    else:
        state[0:4], state[4:8] = data.qpos, data.qvel
    return state


def accelerations(model, data, state: np.ndarray, u: float) -> np.ndarray:
    """qacc at ``state`` with joint torque ``u`` [N m]: (x'', y'', theta1'', theta2'') or (theta1'', theta2'')."""
    import mujoco

    set_state(model, data, state)
    data.ctrl[0] = u
    mujoco.mj_forward(model, data)
    return data.qacc.copy()


def stance_force(model, data, state: np.ndarray, theta_acc: np.ndarray) -> tuple[np.ndarray, float]:
    """((Fx, Fy) ground force on the pinned foot [N], u [N m]) by inverse dynamics of the free model.

    With the foot held (x'' = y'' = 0) and the given angular accelerations, ``mj_inverse``'s
    generalized force on the two slides is the ground reaction force, on theta2 the torque.
    ``model`` must be the free model.
    """
    import mujoco

    set_state(model, data, state)
    data.qacc[:] = (0.0, 0.0, theta_acc[0], theta_acc[1])
    mujoco.mj_inverse(model, data)
    return data.qfrc_inverse[0:2].copy(), float(data.qfrc_inverse[3])
