# The gait atlas of the hop (issue 11): orbit amplitude x phase at the paper's other parameters
# (hop.yaml's robot, phi, poles and flight settings). The hops lie in a thin diagonal band: a
# larger orbit hops at an earlier phase. Below the band the robot takes off with too little
# angular momentum for Eq. 6 (eq6_no_solution); next to it Eq. 6 has solutions but no leg motion
# of the planner's family keeps the masses off the ground (no_clear_leg_motion).
#
# This is the coarse version that runs in CI time (48 points). The target, once the compiled
# simulator and planner make a hop cost a few milliseconds, is a grid that resolves the band:
#   controller.orbit.amplitude: {start: 0.40, stop: 0.70, step: 0.005}   # 61 values
#   controller.orbit.phase: {start: 1.9, stop: 3.9, step: 0.02}          # 101 values: 6161 points
name: hop-map
description: >
  Where the hop of hop.yaml hops, and why not elsewhere: the hop experiment over orbit
  amplitude 0.48-0.62 rad x phase 2.3-3.3 rad, each point's outcome and reason, the hopping
  band, the best hops and the one most like the paper's Section 3.2.
kind: map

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
  t_final: 3.0
  max_step: 0.01

outputs:
  recording: false

grid:
  controller.orbit.amplitude: {start: 0.48, stop: 0.62, step: 0.02}
  controller.orbit.phase: {start: 2.3, stop: 3.3, step: 0.2}
  max_points: 10000

expect:
  - metric: hop_count                 # the band, not a point
    min: 8
  - metric: reason_counts.eq6_no_solution
    min: 1
  - metric: reason_counts.no_clear_leg_motion
    min: 1
  - metric: hop_band.1.min            # amplitude 0.50 rad hops only at late phases ...
    min: 2.9
  - metric: hop_band.5.max            # ... and 0.58 rad only at early ones: a diagonal band
    max: 2.7
  - metric: paper_like.agrees
    min: 7
