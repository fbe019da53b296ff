# Parallel parking with six robots and plant-model mismatch (paper section 5.2): the centre of
# the formation moves sideways from (-0.5, 0, pi/2) to (0.5, 0, pi/2) while the controllers
# predict with the kinematic unicycle and the plant is the multibody robot with PI-controlled
# wheels (fmus/DiffDriveRobot.mo). The paper does not print its formation; this one is a 2x3
# grid in the R frame (x^R along the robots' heading, here the inertial y axis), offsets
# summing to zero (eq. 7), every robot starting at its desired placement around the initial
# centre: pose_i = centre + R(pi/2) offset_i, heading pi/2.
name: parallel_parking_6
seed: 0
duration_s: 600
engine: inproc
robots:
  - {x: 0.1, y: -0.4, theta: 1.5707963267948966}
  - {x: -0.5, y: -0.4, theta: 1.5707963267948966}
  - {x: -1.1, y: -0.4, theta: 1.5707963267948966}
  - {x: 0.1, y: 0.4, theta: 1.5707963267948966}
  - {x: -0.5, y: 0.4, theta: 1.5707963267948966}
  - {x: -1.1, y: 0.4, theta: 1.5707963267948966}
formation:
  goal: {x: 0.5, y: 0.0, theta: 1.5707963267948966}
  offsets:
    - [-0.4, -0.6]
    - [-0.4, 0.0]
    - [-0.4, 0.6]
    - [0.4, -0.6]
    - [0.4, 0.0]
    - [0.4, 0.6]
controller:
  horizon: 20
  dt: 0.25
  iterations: 3
plant:
  fmu: DiffDriveRobot.fmu
  inputs: {v: v_d, omega: omega_d}
  outputs: {x: x, y: y, theta: theta}
  initial_pose: {x: x0, y: y0, theta: theta0}
  parameters: {}
codec:
  name: identity
