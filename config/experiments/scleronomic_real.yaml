# The thesis' scleronomic experiment on the real robot (Section 4.5, Table 4.8), through the sim's
# `realistic` plant: commands and joint states each 10 ms late, states at 100 Hz, noisy quantised
# encoders, lagging servos (README, "Realistic plant"). Every method at 100 Hz, the SDK's rate.
# The controller predicts the angles at the time its command acts (delay_compensation: auto).
#   baxter-ctc run scleronomic_real --method kc
#   baxter-ctc launch scleronomic_real --mode realtime --bag out/real.bag   # the baxter profile
extends: scleronomic.yaml
experiment:
  name: scleronomic_real
delay_compensation: auto
state_filter_time: 0.1         # s: low-pass on the predictor correction (encoder noise)
tuning:
  profile: thesis              # the thesis' robot gains at 100 Hz (auto would retune them for T = 10 ms)
sim:
  plant: realistic
  seed: 0
  ros_profile: baxter       # launches speak the real robot's interface
set:
  methods.kc.T: 0.01
  methods.kc.k_b: 500.0     # Table 4.8, robot
  methods.kc.k_r: 5.0
  methods.kc.normalisation: raw   # the robot's gains are on the raw w (peak-normalised, 500 drives KC
                                  # into degraded steps: 130 mm RMS, 65 % of the run degraded)
  methods.qp.T: 0.01
  methods.sqp.T: 0.01
  methods.sqp.alpha: 0.90   # Table 4.8, robot
