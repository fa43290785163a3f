# Figures 7 and 8: one cycle of the hopping gait. The robot starts standing at the equilibrium of
# phi = pi - 0.5; the regulator excites it toward a large orbit until it takes off (after some
# sliding), the flight planner rotates the leg once so that the drift from the angular momentum is
# cancelled by the holonomy (Eqs. 5-6), and after landing the regulator returns it to the
# equilibrium. The amplitude is the middle of the hopping window 0.52-0.56 rad that
# experiments/hop-amplitudes.yaml finds at this phase (see its report).
name: hop
description: >
  Hopping gait (paper Section 3.2): excite from the equilibrium on an orbit of amplitude 0.54 rad,
  take off, rotate theta2 by -2 pi (n = 1) so that theta1 changes by +2 pi, land in the take-off
  configuration and return to the equilibrium.
kind: simulate

robot: {}

initial:
  equilibrium: true

controller:
  type: hop
  phi: pi - 0.5
  orbit:
    amplitude: 0.54            # [rad]; the pinned robot could not follow this orbit all the way:
    phase: 2.7                 # its tip would touch the ground, but the robot takes off first
    allow_under_ground: true
  poles: [-5, -5, -5, -5]      # the paper's regulator poles
  flight:
    n_max: 3
    alpha1: 10.0               # computed-torque error poles both at -5 1/s
    alpha2: 25.0

simulation:
  t_final: 4.0
  max_step: 0.01

expect:
  - metric: outcome
    equals: hopped
  - metric: n
    equals: 1
  - metric: landing_error_theta1
    max: 0.001
  - metric: landing_error_theta2
    max: 0.001
  - metric: final_distance_from_equilibrium
    max: 0.01
