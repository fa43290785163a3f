# Passive drop: the unactuated robot (u = 0) released from rest 0.3 m above the ground.
name: drop
description: "Passive robot (zero torque) dropped from y = 0.3 m at theta1 = 0.81, theta2 = 1.02 rad"
kind: simulate

robot: {}                # the paper's Section 3 values

initial:
  x: 0.0                 # foot position [m]
  y: 0.3                 # foot height [m]
  theta1: 0.81           # [rad]
  theta2: 1.02           # [rad]

controller:
  type: zero

simulation:
  t_final: 1.0           # [s]

expect:
  - metric: outcome
    equals: fell             # unactuated, the robot collapses after landing
  - metric: event_counts.touchdown
    min: 1
