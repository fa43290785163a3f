# resolved twolink spec; spec_hash: 3c057b892532024fcf97b0b0d99b2fa5bf3276ee92813b17ba6aead92f48d790
name: gait-continuous
description: 'Continuous hopping gait at the paper''s parameters (no rest between
  hops; the regulator rejoins the orbit at phase 4.2 rad at each landing): how far
  it gets, why it fails (Eq. 6 at the take-offs), the return map where Newton''s method
  stops, and a search over amplitudes and rejoin phases.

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
    rejoin: 4.2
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
return_map:
  enabled: true
  tol: 1.0e-06
  initial_jacobian: finite_difference
  newton_step: 0.001
  max_iterations: 30
  fd_steps: [0.0001, 3.0e-05]
  central: false
  perturbed_starts: 2
  perturbation: 0.001
  perturbed_hops: 3
  cycle_time: 3.0
gait_search:
  amplitudes: [0.46, 0.48, 0.5, 0.52, 0.53, 0.54, 0.55, 0.56, 0.58, 0.6, 0.62]
  rejoin: [nearest, 0.0, 0.1309, 0.2618, 0.3927, 0.5236, 0.6545, 0.7854, 0.9163, 1.0472,
    1.1781, 1.309, 1.4399, 1.5708, 1.7017, 1.8326, 1.9635, 2.0944, 2.2253, 2.3562,
    2.4871, 2.618, 2.7489, 2.8798, 3.0107, 3.1416, 3.2725, 3.4034, 3.5343, 3.6652,
    3.7961, 3.927, 4.0579, 4.1888, 4.3197, 4.4506, 4.5815, 4.7124, 4.8433, 4.9742,
    5.1051, 5.236, 5.3669, 5.4978, 5.6287, 5.7596, 5.8905, 6.0214, 6.1523]
grid: null
outputs:
  recording: true
  dataset: true
  report: true
  frame_spacing: 0.08
  points: metrics
expect:
- metric: hops_completed
  equals: null
  approx: null
  tol: null
  min: null
  max: 7.0
- metric: fixed_point_converged
  equals: false
  approx: null
  tol: null
  min: null
  max: null
- metric: spectral_radius
  equals: null
  approx: null
  tol: null
  min: 1.0
  max: null
- metric: max_landing_error
  equals: null
  approx: null
  tol: null
  min: null
  max: 1.0e-06
- metric: search_max_hops
  equals: null
  approx: null
  tol: null
  min: null
  max: 7.0
