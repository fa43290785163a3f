# Figures 5 and 6: the sliding gait. The regulator follows the smaller orbit of Figure 4, whose
# ground force leaves the static friction cone on its left side (Fx < 0) once per period.
name: slide
description: >
  Sliding gait (paper Section 3.1): the stance regulator u = alpha(x) + k (x - w(t)) follows an
  orbit of amplitude 0.15 rad about the equilibrium of phi = pi - 0.5; the foot slides
  periodically, in one direction only.
kind: simulate

robot: {}

initial:
  on_orbit: true               # start on the reference orbit, foot at rest at x = 0

controller:
  type: regulator
  phi: pi - 0.5
  orbit:
    amplitude: 0.15            # [rad]
    phase: 0.0                 # start with theta1 at its maximum
  poles: [-5, -5, -5, -5]

simulation:
  t_final: 5.0
  max_step: 0.01

expect:
  - metric: outcome
    equals: slid
  - metric: slide_direction
    equals: "+x"
  - metric: left_ground
    equals: false
  - metric: max_tracking_error_theta1
    max: 0.05
