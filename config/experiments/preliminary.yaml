# Thesis Section 4.2: track (4.9) for 40 s with no constraint and no manipulability term.
experiment:
  name: preliminary
  duration: 40.0
initial_joint_angles: [0.5235987756, -0.5235987756, 1.0471975512, 0.7853981634, -1.0471975512, 0.7853981634, 0.0]  # Table 4.2
trajectory:
  type: thesis_4_9
  amplitude: [0.015, 0.045, 0.030]
  period: 20.0
constraints: []
manipulability:
  link: 4
  selection: position
method: kc
methods:
  kc:
    T: 0.05
    K_p: [2.5, 3.0, 3.75]
    k_b: 0.0
    k_r: 0.0
  qp:
    T: 0.012
    k_1: 6.0
    alpha_b: 0.0            # minimum-norm command
    alpha_r: 0.0
  sqp:
    T: 0.05
    objective: min_norm
