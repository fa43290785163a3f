# Beyond the paper: the continuous hopping gait kept going by choosing, at each landing, where on
# the orbit the regulator rejoins it. gait-continuous.yaml finds that no fixed rejoin phase (nor
# the nearest one) gives more than three continuous hops at these parameters. Here the controller
# acts once per hop on the gait's return map: at each landing it simulates the next cycle from
# each of 36 orbit phases and rejoins at the one whose next landing is nearest the first landing
# (controller.gait.rejoin: predictive). The gait then completes its eight hops without a rest.
# The prediction is the same simulation the run then makes, so each predicted landing is the one
# that happens.
name: gait-predictive
description: >
  Continuous hopping gait at the paper's parameters with the rejoin phase chosen at each landing
  by predicting the next cycle from 36 phases (the one landing nearest the first landing): eight
  hops without a rest, where no fixed rejoin phase gives more than three.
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
    rejoin: predictive        # chosen at each landing (see above)

simulation:
  t_final: 10.0
  max_step: 0.01

expect:
  - metric: hops_completed
    equals: 8
  - metric: max_landing_error   # every hop lands in its take-off configuration
    max: 1.0e-6
