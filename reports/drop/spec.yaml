# resolved twolink spec; spec_hash: c146906286f7130f2dda73f9f9acf48df91fff7ee5a2bbbcf4d1c8cf0fb23076
name: drop
description: Passive robot (zero torque) dropped from y = 0.3 m at theta1 = 0.81,
  theta2 = 1.02 rad
kind: simulate
robot:
  m1: 2.0
  m2: 7.0
  m3: 7.0
  l1: 0.5
  l2: 0.75
  g: 9.8
  mu_s: 0.5
  mu_d: 0.4
initial:
  equilibrium: false
  on_orbit: false
  x: 0.0
  y: 0.3
  theta1: 0.81
  theta2: 1.02
  dx: 0.0
  dy: 0.0
  dtheta1: 0.0
  dtheta2: 0.0
controller:
  type: zero
simulation:
  t_final: 1.0
  rtol: 1.0e-09
  atol: 1.0e-10
  max_step: 0.01
  sample_rate: 200.0
  method: RK45
analysis: null
sweep: null
outputs:
  recording: true
  dataset: true
  report: true
  frame_spacing: 0.08
expect: []
