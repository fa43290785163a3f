# resolved twolink spec; spec_hash: e1b7e811f2b6ac77ca3e93040382c6eacc6df1ca8d024a7955f7f63a53bc7e90
name: slide
description: 'Sliding gait (paper Section 3.1): the stance regulator u = alpha(x)
  + k (x - w(t)) follows an orbit of amplitude 0.15 rad about the equilibrium of phi
  = pi - 0.5; the foot slides periodically, in one direction only.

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
  equilibrium: false
  on_orbit: true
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
    amplitude: 0.15
    phase: 0.0
    allow_under_ground: false
  poles: [-5.0, -5.0, -5.0, -5.0]
  torque_limit: null
  singular_tol: 1.0e-06
simulation:
  t_final: 5.0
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
  equals: slid
  approx: null
  tol: null
  min: null
  max: null
- metric: slide_direction
  equals: +x
  approx: null
  tol: null
  min: null
  max: null
- metric: left_ground
  equals: false
  approx: null
  tol: null
  min: null
  max: null
- metric: max_tracking_error_theta1
  equals: null
  approx: null
  tol: null
  min: null
  max: 0.05
