# resolved twolink spec; spec_hash: 4271638e6868723f04a3918a5752424e7eeef3e0cf0a14aee9a3b8fceca0cf42
name: hop-amplitudes
description: 'The hop experiment (hop.yaml) repeated over orbit amplitudes 0.40-0.62
  rad at phase 2.7 rad: small orbits only slide, a window of amplitudes hops, and
  larger ones take off with a momentum for which no leg motion of the planner''s family
  cancels the drift with the masses off the ground.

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
    amplitude: 0.52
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
  recording: false
  dataset: false
  report: false
  frame_spacing: 0.08
  points: metrics
expect: []
