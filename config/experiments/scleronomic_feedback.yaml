# Beyond the thesis: the scleronomic experiment with position-level constraint feedback. v_d is
# corrected by -k_c times the accumulated drift, so F_c returns to the surface it started on.
extends: scleronomic.yaml
experiment:
  name: scleronomic_feedback
set:
  constraints.0.feedback_gain: 2.0    # k_c, 1/s
