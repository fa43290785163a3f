# resolved twolink spec; spec_hash: b41bb49dabe1a732b4f5bfb6e047463c7696a7e21f7337e269a2109884de3ff8
name: drop
description: Passive robot (zero torque) dropped from y = 0.3 m at theta1 = 0.81,
  theta2 = 1.02 rad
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
  on_orbit: false
  x: 0.0
  y: 0.3
  theta1: 0.81
  theta2: 1.02
  dx: 0.0
  dy: 0.0
  dtheta1: 0.0
  dtheta2: 0.0
controller:
  type: zero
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
  equals: fell
  approx: null
  tol: null
  min: null
  max: null
- metric: event_counts.touchdown
  equals: null
  approx: null
  tol: null
  min: 1.0
  max: null
