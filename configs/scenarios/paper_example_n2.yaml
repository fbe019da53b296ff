# The paper's exemplary two-robot task (section 5.1): initial state z(t0) and
# desired output y_d^R as printed there (rounded to two decimals in the paper).
name: paper_example_n2
seed: 0
duration_s: 200
engine: inproc
robots:
  - {x: -11.51, y: -10.22, theta: -0.11}
  - {x: -9.76, y: -9.50, theta: -0.11}
formation:
  goal: {x: -15.43, y: -6.93, theta: 2.52}
  offsets:
    - [-0.88, -0.36]
    - [0.88, 0.36]
controller:
  horizon: 20
  dt: 0.25
  iterations: 3
codec:
  name: identity
