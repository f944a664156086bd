# The thesis' rheonomic experiment on the real robot (Section 4.6, Table 4.11), through the sim's
# `realistic` plant (README, "Realistic plant"); every method at 100 Hz, delay compensation on.
extends: rheonomic.yaml
experiment:
  name: rheonomic_real
delay_compensation: auto
state_filter_time: 0.1         # s: low-pass on the predictor correction (encoder noise)
tuning:
  profile: thesis              # the thesis' robot gains at 100 Hz (auto would retune them for T = 10 ms)
sim:
  plant: realistic
  seed: 0
  ros_profile: baxter
set:
  methods.kc.T: 0.01
  methods.qp.T: 0.01
  methods.qp.derivatives: gradient_only  # the exact w_b Hessian blows up near theta_3 = pi/2 (w_b = 0,
                            # a kink): eigenvalues up to 2e7 there swing P each period, and the
                            # noise made it chatter (2.8x the noise-free run); without it 1.0x
  methods.sqp.T: 0.01
  methods.sqp.alpha: 0.33   # Table 4.11, robot
  methods.sqp.normalisation: raw  # Table 4.11 states alpha on the raw w; on w / max w 0.33 chattered
                                  # (0.0088 rad/s per period, 8x raw) and drifted 0.80 mm with feedback
