# The hopping gait (issue 12): the hop of experiments/hop.yaml repeated eight times the paper's
# way (Section 3.2: "this can be repeated as needed for a hopping gait"): after each landing the
# regulator recovers toward the equilibrium for rest_time, then excites the robot on the orbit
# again. The per-hop table, the gait metrics (speed, stride, cost of transport) and the Poincaré
# return map at the landing section. Without the rest (the continuous gait), none of the amplitudes
# and rejoin phases searched in experiments/gait-continuous.yaml gets past 3 hops.
name: gait
description: >
  Hopping gait of eight hops (paper Section 3.2, repeated): excite from the equilibrium on the
  orbit of amplitude 0.54 rad, hop with one leg turn (n = 1), land in the take-off configuration,
  rest 1 s at the equilibrium and hop again. Poincaré return map at the landing section: fixed
  point, eigenvalues at two finite-difference steps, perturbed starts.
kind: gait

robot: {}

initial:
  equilibrium: true

controller:
  type: hop
  phi: pi - 0.5
  orbit:
    amplitude: 0.54
    phase: 2.7
    allow_under_ground: true
  poles: [-5, -5, -5, -5]
  flight:
    n_max: 3
    alpha1: 10.0
    alpha2: 25.0
  gait:
    mode: rest
    hops: 8
    rest_time: 1.0            # [s] at the equilibrium between a landing and the next excitation

simulation:
  t_final: 17.5
  max_step: 0.01

return_map:
  tol: 1.0e-6                 # max |P(s) - s| [rad, m/s, rad/s]; P itself is computed to ~1e-7
  initial_jacobian: zero      # a contracting map: start Newton as a fixed-point iteration
  fd_steps: [1.0e-4, 3.0e-5]  # relative steps; forward differences
  central: false
  perturbed_starts: 2
  perturbation: 1.0e-3
  perturbed_hops: 2
  cycle_time: 3.5             # [s] one cycle lasts about 2 s

expect:
  - metric: outcome
    equals: completed
  - metric: hops_completed     # all eight hops landed as planned
    min: 8
  - metric: max_landing_error  # each hop lands in its take-off configuration (mod 2 pi)
    max: 1.0e-6
  - metric: min_clearance_joint
    min: 0.0
  - metric: fixed_point_converged
    equals: true
  - metric: spectral_radius    # the rest gait is contracting
    max: 1.0
  - metric: eigenvalue_difference  # the Jacobian's eigenvalues agree at the two steps
    max: 0.01
