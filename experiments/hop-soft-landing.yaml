# Beyond the paper: hop.yaml with a softer recovery. With the paper's recovery (the regulator
# steering straight to the equilibrium) the error term at landing demands a torque that pulls
# the foot off the ground again for about 13 ms. Here the recovery reference starts at the
# landing state and settles on the equilibrium with a 0.1 s time constant: no bounce.
name: hop-soft-landing
description: >
  The hop of hop.yaml with a soft recovery after landing (controller.recovery_time = 0.1 s): the
  regulator's reference leaves the landing state and settles on the equilibrium, so the foot
  stays on the ground after touchdown.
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
  recovery_time: 0.1           # [s] reference from the landing state to the equilibrium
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
  - metric: bounces_after_landing
    equals: 0
