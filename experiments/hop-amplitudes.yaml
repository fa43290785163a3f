# Which orbits hop: the hop experiment over a range of orbit amplitudes at hop.yaml's phase.
name: hop-amplitudes
description: >
  The hop experiment (hop.yaml) repeated over orbit amplitudes 0.40-0.62 rad at phase 2.7 rad:
  small orbits only slide, a window of amplitudes hops, and larger ones take off with a momentum
  for which no leg motion of the planner's family cancels the drift with the masses off the ground.
kind: sweep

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

simulation:
  t_final: 4.0
  max_step: 0.01

sweep:
  parameter: controller.orbit.amplitude
  values: [0.40, 0.42, 0.44, 0.46, 0.48, 0.50, 0.51, 0.52, 0.53, 0.54, 0.55, 0.56, 0.58, 0.60, 0.62]

outputs:
  recording: false

expect:
  - metric: outcome_counts.hopped   # the hopping window of the README and hop.yaml
    min: 3
  - metric: outcome_counts.slid
    min: 1
