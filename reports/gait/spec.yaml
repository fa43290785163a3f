# resolved twolink spec; spec_hash: a916675fda17521c747ec1ecafebd8e9d2658f00ba0fcba8badb2c89c027de79
name: gait
description: 'Hopping gait of eight hops (paper Section 3.2, repeated): excite from
  the equilibrium on the orbit of amplitude 0.54 rad, hop with one leg turn (n = 1),
  land in the take-off configuration, rest 1 s at the equilibrium and hop again. Poincaré
  return map at the landing section: fixed point, eigenvalues at two finite-difference
  steps, perturbed starts.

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
    mode: rest
    hops: 8
    rest_time: 1.0
    rejoin: nearest
simulation:
  t_final: 17.5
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
  initial_jacobian: zero
  newton_step: 0.001
  max_iterations: 30
  fd_steps: [0.0001, 3.0e-05]
  central: false
  perturbed_starts: 2
  perturbation: 0.001
  perturbed_hops: 2
  cycle_time: 3.5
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
  equals: completed
  approx: null
  tol: null
  min: null
  max: null
- metric: hops_completed
  equals: null
  approx: null
  tol: null
  min: 8.0
  max: null
- metric: max_landing_error
  equals: null
  approx: null
  tol: null
  min: null
  max: 1.0e-06
- metric: min_clearance_joint
  equals: null
  approx: null
  tol: null
  min: 0.0
  max: null
- metric: fixed_point_converged
  equals: true
  approx: null
  tol: null
  min: null
  max: null
- metric: spectral_radius
  equals: null
  approx: null
  tol: null
  min: null
  max: 1.0
- metric: eigenvalue_difference
  equals: null
  approx: null
  tol: null
  min: null
  max: 0.01
