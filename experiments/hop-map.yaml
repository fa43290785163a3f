# The gait atlas of the hop (issue 11): orbit amplitude x phase at the paper's other parameters
# (hop.yaml's robot, phi, poles and flight settings), 45 x 81 = 3645 points, fine enough to resolve
# the band. The hops lie in a thin diagonal band: a larger orbit hops at an earlier phase. Below
# the band the robot takes off with too little angular momentum for Eq. 6 (eq6_no_solution); next
# to it Eq. 6 has solutions but no leg motion of the planner's family keeps the masses off the
# ground (no_clear_leg_motion). With the compiled simulator a point costs about 15 ms, so the map
# runs in under a minute on one core (and much faster a second time: the points are cached).
name: hop-map
description: >
  Where the hop of hop.yaml hops, and why not elsewhere: the hop experiment over orbit
  amplitude 0.44-0.66 rad x phase 1.9-3.9 rad, each point's outcome and reason, the hopping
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
  controller.orbit.amplitude: {start: 0.44, stop: 0.66, step: 0.005}   # 45 values
  controller.orbit.phase: {start: 1.9, stop: 3.9, step: 0.025}         # 81 values
  max_points: 10000

expect:
  - metric: hop_count                 # the band, not a point
    min: 400
  - metric: reason_counts.eq6_no_solution
    min: 1
  - metric: reason_counts.no_clear_leg_motion
    min: 1
  - metric: hop_extent.0.min          # no orbit below 0.48 rad hops ...
    min: 0.48
  - metric: hop_extent.0.max          # ... and none above 0.63 rad
    max: 0.63
  - metric: hop_band.12.min           # amplitude 0.50 rad hops only at late phases ...
    min: 2.95
  - metric: hop_band.28.max           # ... and 0.58 rad only at early ones: a diagonal band
    max: 2.7
  - metric: paper_like.agrees
    min: 7
