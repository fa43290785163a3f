# Beyond the paper: the hop of hop.yaml from a 2 cm drop. The robot lands, recovers for the 2 s
# rest at the equilibrium, and is then excited on the orbit (its clock restarted at the orbit's
# phase). With the paper's excitation (excitation_time: 0) the reference is the orbit from that
# moment, away from the robot, and the regulator's error term makes the torque jump by 139 N m:
# the foot is thrown off at the rest's end (t = 2.064 s) with no flight of Eq. 6 to plan
# (no_drift_cancellation).
# Here (controller.excitation_time = 0.1 s) the reference starts at the robot's state and settles
# on the orbit with a 0.1 s time constant: the torque is continuous, the foot slides, takes off
# half a second later and hops. The landings use the soft recovery of hop-soft-landing.yaml.
name: hop-drop
description: >
  hop.yaml dropped from 2 cm at orbit phase 4.1 rad: land, rest 2 s, then a smooth excitation
  (controller.excitation_time = 0.1 s: the reference leaves the robot's state and settles on the
  orbit), take off, rotate theta2 by -2 pi (n = 1), land in the take-off configuration and
  return to the equilibrium.
kind: simulate

robot: {}

initial:
  equilibrium: true
  y: 0.02                      # [m] foot height at the start: a drop

controller:
  type: hop
  phi: pi - 0.5
  orbit:
    amplitude: 0.54            # [rad], as hop.yaml
    phase: 4.1                 # [rad] at the start of the excitation (the rest's end)
    allow_under_ground: true
  poles: [-5, -5, -5, -5]      # the paper's regulator poles
  excitation_time: 0.1         # [s] reference from the robot's state to the orbit
  recovery_time: 0.1           # [s] reference from the landing state to the equilibrium
  flight:
    n_max: 3
    alpha1: 10.0               # computed-torque error poles both at -5 1/s
    alpha2: 25.0

simulation:
  t_final: 5.0
  max_step: 0.01

expect:
  - metric: outcome
    equals: hopped
  - metric: takeoff_time       # [s] not at the rest's end (2.064 s): the foot is not thrown off
    min: 2.3
  - metric: n
    equals: 1
  - metric: landing_error_theta1
    max: 0.001
  - metric: landing_error_theta2
    max: 0.001
  - metric: final_distance_from_equilibrium
    max: 0.01
  - metric: bounces_after_landing
    equals: 0
