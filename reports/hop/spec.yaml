# resolved twolink spec; spec_hash: 228c0c80faf4cc8b710f4e17c95ee2133d67b8b4bb421c9f68c64a12dab5fe2e
name: hop
description: 'Hopping gait (paper Section 3.2): excite from the equilibrium on an
  orbit of amplitude 0.54 rad, take off, rotate theta2 by -2 pi (n = 1) so that theta1
  changes by +2 pi, land in the take-off configuration and return to the equilibrium.

  '
kind: simulate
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
  type: hop
  phi: 2.641592653589793
  orbit:
    amplitude: 0.54
    phase: 2.7
    allow_under_ground: true
  poles: [-5.0, -5.0, -5.0, -5.0]
  torque_limit: null
  singular_tol: 1.0e-06
  flight:
    n_max: 3
    alpha1: 10.0
    alpha2: 25.0
    coefficients: 1
    min_clearance: 0.01
  recovery_time: 0.0
  excitation_time: 0.0
  gait: null
simulation:
  t_final: 4.0
  rtol: 1.0e-09
  atol: 1.0e-10
  max_step: 0.01
  sample_rate: 200.0
  method: compiled
  max_samples: 100000
  max_rhs_evals: 2000000
  max_wall_time: null
analysis: null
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
- metric: outcome
  equals: hopped
  approx: null
  tol: null
  min: null
  max: null
- metric: n
  equals: 1
  approx: null
  tol: null
  min: null
  max: null
- metric: landing_error_theta1
  equals: null
  approx: null
  tol: null
  min: null
  max: 0.001
- metric: landing_error_theta2
  equals: null
  approx: null
  tol: null
  min: null
  max: 0.001
- metric: final_distance_from_equilibrium
  equals: null
  approx: null
  tol: null
  min: null
  max: 0.01
