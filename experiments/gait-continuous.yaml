# The continuous hopping gait (issue 12): the hop of experiments/hop.yaml repeated without a rest:
# at each landing the regulator goes straight back onto the exciting orbit. Within what was searched
# no such gait of eight hops was found at the paper's parameters; this experiment shows how far it
# gets and why it stops, computed:
# - the gait at the rejoin phase 4.2 rad (where the longest continuous runs were found) completes
#   three hops and fails at the fourth take-off: p_theta1 T drifts out of the window in which
#   Eq. 6 has a solution (see the take-off table);
# - Newton's method on the return map finds no fixed point: it stops on the edge of the map's
#   domain (residual 0.21), where the Jacobian has a real eigenvalue near 1.9. That is not a fixed
#   point, so it says nothing about the stability of a gait;
# - the search (gait_search) runs the gait at 11 orbit amplitudes x 49 rejoin phases (the nearest
#   phase and 48 fixed ones), with the poles, phi and the orbit phase fixed as below; no run
#   completes more than 3 hops. Other poles, phi, orbit phases or flight settings were not searched.
name: gait-continuous
description: >
  Continuous hopping gait at the paper's parameters (no rest between hops; the regulator rejoins
  the orbit at phase 4.2 rad at each landing): how far it gets, why it fails (Eq. 6 at the
  take-offs), the return map where Newton's method stops, and a search over amplitudes and
  rejoin phases.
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
    mode: continuous
    hops: 8
    rejoin: 4.2               # [rad] orbit phase rejoined at each landing

simulation:
  t_final: 10.0
  max_step: 0.01

return_map:
  tol: 1.0e-6                 # P itself is computed to ~1e-7
  initial_jacobian: finite_difference  # no contraction to lean on: a Newton step from the start
  newton_step: 1.0e-3
  fd_steps: [1.0e-4, 3.0e-5]
  central: false
  perturbed_starts: 2
  perturbation: 1.0e-3
  perturbed_hops: 3
  cycle_time: 3.0

gait_search:                  # the gait at every amplitude x rejoin phase: nearest and 48 phases 2 pi k / 48
  amplitudes: [0.46, 0.48, 0.5, 0.52, 0.53, 0.54, 0.55, 0.56, 0.58, 0.6, 0.62]
  rejoin: [nearest, 0, 0.1309, 0.2618, 0.3927, 0.5236, 0.6545, 0.7854, 0.9163, 1.0472, 1.1781, 1.309,
           1.4399, 1.5708, 1.7017, 1.8326, 1.9635, 2.0944, 2.2253, 2.3562, 2.4871, 2.618, 2.7489,
           2.8798, 3.0107, 3.1416, 3.2725, 3.4034, 3.5343, 3.6652, 3.7961, 3.927, 4.0579, 4.1888,
           4.3197, 4.4506, 4.5815, 4.7124, 4.8433, 4.9742, 5.1051, 5.236, 5.3669, 5.4978, 5.6287,
           5.7596, 5.8905, 6.0214, 6.1523]

expect:
  - metric: hops_completed      # the continuous gait does not reach eight hops here
    max: 7
  - metric: fixed_point_converged
    equals: false
  - metric: spectral_radius     # where Newton stops (no fixed point) the Jacobian has an eigenvalue above 1
    min: 1.0
  - metric: max_landing_error   # the hops it does complete land as planned
    max: 1.0e-6
  - metric: search_max_hops     # no amplitude and phase searched gives eight continuous hops
    max: 7
