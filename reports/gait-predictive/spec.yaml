# resolved twolink spec; spec_hash: dc82560878013030c7e0e62e3c73ae45088c407e37c2861f47cd07877a4f287c
name: gait-predictive
description: 'Continuous hopping gait at the paper''s parameters with the rejoin phase
  chosen at each landing by predicting the next cycle from 36 phases (the one landing
  nearest the first landing): eight hops without a rest, where no fixed rejoin phase
  gives more than three.

  '
kind: gait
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
  gait:
    mode: continuous
    hops: 8
    rest_time: 2.0
    rejoin: predictive
simulation:
  t_final: 10.0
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
- metric: hops_completed
  equals: 8
  approx: null
  tol: null
  min: null
  max: null
- metric: max_landing_error
  equals: null
  approx: null
  tol: null
  min: null
  max: 1.0e-06
