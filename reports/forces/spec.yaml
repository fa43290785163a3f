# resolved twolink spec; spec_hash: d77f673766bf5e66cf8212fc1c1f8fd71640698cf096aeeadcf4c90860f3e9c8
name: forces
description: 'Ground reaction force (Fx, Fy) along a small orbit that leaves the static
  friction cone on one side only and a large orbit that needs Fy < 0 (paper Figure
  4), with the paper''s parameters.

  '
kind: orbit_forces
robot:
  m1: 2.0
  m2: 7.0
  m3: 7.0
  l1: 0.5
  l2: 0.75
  g: 9.8
  mu_s: 0.5
  mu_d: 0.4
  restitution: 0.0
initial:
  equilibrium: true
  on_orbit: false
  x: 0.0
  y: 0.0
  theta1: null
  theta2: null
  dx: 0.0
  dy: 0.0
  dtheta1: 0.0
  dtheta2: 0.0
controller:
  type: regulator
  phi: 2.641592653589793
  orbit:
    amplitude: 0.2
    phase: 0.0
    allow_under_ground: false
  poles: [-5.0, -5.0, -5.0, -5.0]
  torque_limit: null
  singular_tol: 1.0e-06
simulation:
  t_final: 1.0
  rtol: 1.0e-09
  atol: 1.0e-10
  max_step: 0.01
  sample_rate: 200.0
  method: compiled
  max_samples: 100000
  max_rhs_evals: 2000000
  max_wall_time: null
analysis:
  amplitudes: [0.15, 0.35]
  scan:
    min: 0.01
    max: 0.45
    steps: 89
sweep: null
return_map: null
gait_search: null
grid: null
outputs:
  recording: true
  dataset: true
  report: true
  frame_spacing: 0.08
  points: metrics
expect:
- metric: cone_exit_amplitude
  equals: null
  approx: null
  tol: null
  min: 0.05
  max: 0.15
- metric: negative_fy_amplitude
  equals: null
  approx: null
  tol: null
  min: 0.15
  max: 0.35
