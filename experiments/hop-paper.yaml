# The hop most like the paper's Section 3.2, found by the gait map (issue 11): of the 547 hops of
# experiments/hop-map.yaml (amplitude x phase at the paper's other parameters, 3645 points) the one
# that agrees with the most of the section's statements, ties broken by the advance closest to the
# paper's 0.4 m (the criteria of a hop's report; see docs/map.md). It meets 7 of 9: it slides
# before take-off, turns the leg once (n = 1, theta2 -2 pi, theta1 +2 pi), lands in its take-off
# configuration, the foot comes within about 2 cm of the ground in flight, it advances about
# 0.40 m and returns to the equilibrium. It misses two: its take-off state is about 0.44 rad from
# the desired one (no hop of the map comes within the 0.1 rad criterion; the closest is 0.33 rad),
# and the foot bounces off for about 16 ms after touchdown (the map's hops that do not bounce
# advance only 0.21-0.28 m).
name: hop-paper
description: >
  The hop most like the paper's Section 3.2 (from the gait map): orbit amplitude 0.58 rad at
  phase 2.55 rad; it advances about 0.40 m with the foot passing about 2 cm above the ground.
kind: simulate

robot: {}

initial:
  equilibrium: true

controller:
  type: hop
  phi: pi - 0.5
  orbit:
    amplitude: 0.58
    phase: 2.55
    allow_under_ground: true
  poles: [-5, -5, -5, -5]
  flight:
    n_max: 3
    alpha1: 10.0
    alpha2: 25.0

simulation:
  t_final: 4.0
  max_step: 0.01

expect:
  - metric: outcome
    equals: hopped
  - metric: n
    equals: 1
  - metric: advance
    approx: 0.4
    tol: 0.05
  - metric: min_clearance_foot
    max: 0.05
  - metric: slides_before_takeoff
    min: 1
  - metric: final_distance_from_equilibrium
    max: 0.01
