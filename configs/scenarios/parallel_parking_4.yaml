# Parallel parking with four robots (paper section 5.4, the Raspberry Pi experiments):
# the formation centre moves sideways from (-0.5, 0, pi/2) to (0.5, 0, pi/2), T = 200 s,
# multibody plant with PI-controlled wheels, kinematic prediction model. The paper does
# not print its formation; this one is a 2x2 grid in the R frame (offsets sum to zero,
# eq. 7), every robot starting at its desired placement around the initial centre.
name: parallel_parking_4
seed: 0
duration_s: 200
engine: inproc
robots:
  - {x: -0.1, y: -0.3, theta: 1.5707963267948966}
  - {x: -0.9, y: -0.3, theta: 1.5707963267948966}
  - {x: -0.1, y: 0.3, theta: 1.5707963267948966}
  - {x: -0.9, y: 0.3, theta: 1.5707963267948966}
formation:
  goal: {x: 0.5, y: 0.0, theta: 1.5707963267948966}
  offsets:
    - [-0.3, -0.4]
    - [-0.3, 0.4]
    - [0.3, -0.4]
    - [0.3, 0.4]
controller:
  horizon: 20
  dt: 0.25
  iterations: 3
plant:
  fmu: DiffDriveRobot.fmu
codec:
  name: identity
