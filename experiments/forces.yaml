# Figure 4: the ground reaction force the pinned robot (the Acrobot) needs along two orbits of
# Eqs. 1-4, against the static friction cone Fy = |Fx| / mu_s.
name: forces
description: >
  Ground reaction force (Fx, Fy) along a small orbit that leaves the static friction cone on one
  side only and a large orbit that needs Fy < 0 (paper Figure 4), with the paper's parameters.
kind: orbit_forces

robot: {}                      # the paper's Section 3 values

initial:
  equilibrium: true

controller:
  type: regulator
  phi: pi - 0.5

analysis:
  amplitudes: [0.15, 0.35]     # largest deviation of theta1 from the equilibrium [rad]
  scan: {min: 0.01, max: 0.45, steps: 89}

simulation:
  t_final: 1.0

expect:
  - metric: cone_exit_amplitude
    min: 0.05
    max: 0.15
  - metric: negative_fy_amplitude
    min: 0.15
    max: 0.35
