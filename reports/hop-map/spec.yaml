# resolved twolink spec; spec_hash: 9687407ba545ee0c1351aa318318ca1394e5e076816a4ced47245e28d418c265
name: hop-map
description: 'Where the hop of hop.yaml hops, and why not elsewhere: the hop experiment
  over orbit amplitude 0.44-0.66 rad x phase 1.9-3.9 rad, each point''s outcome and
  reason, the hopping band, the best hops and the one most like the paper''s Section
  3.2.

  '
kind: map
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
  t_final: 3.0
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
grid:
  controller.orbit.amplitude:
    start: 0.44
    stop: 0.66
    step: 0.005
  controller.orbit.phase:
    start: 1.9
    stop: 3.9
    step: 0.025
  max_points: 10000
outputs:
  recording: false
  dataset: true
  report: true
  frame_spacing: 0.08
  points: metrics
expect:
- metric: hop_count
  equals: null
  approx: null
  tol: null
  min: 400.0
  max: null
- metric: reason_counts.eq6_no_solution
  equals: null
  approx: null
  tol: null
  min: 1.0
  max: null
- metric: reason_counts.no_clear_leg_motion
  equals: null
  approx: null
  tol: null
  min: 1.0
  max: null
- metric: hop_extent.0.min
  equals: null
  approx: null
  tol: null
  min: 0.48
  max: null
- metric: hop_extent.0.max
  equals: null
  approx: null
  tol: null
  min: null
  max: 0.63
- metric: hop_band.12.min
  equals: null
  approx: null
  tol: null
  min: 2.95
  max: null
- metric: hop_band.28.max
  equals: null
  approx: null
  tol: null
  min: null
  max: 2.7
- metric: paper_like.agrees
  equals: null
  approx: null
  tol: null
  min: 7.0
  max: null
