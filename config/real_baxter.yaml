# The controller against the real Baxter (right arm), through a ROS 1 <-> ROS 2 bridge that
# carries /robot/joint_states and baxter_core_msgs/JointCommand (see README, "Running on the
# real Baxter"). baxter_core_msgs must be installed on this machine.
#   ros2 run baxter_ctc controller_node --ros-args --params-file config/real_baxter.yaml
#   ros2 service call /controller/start std_srvs/srv/Trigger      # starts the motion
# The same file drives the sim in its baxter profile (sim_node with profile: baxter).
controller:
  ros__parameters:
    experiment_file: scleronomic
    # KC: its solve takes well under a millisecond, so 100 Hz holds with margin on any machine.
    method: kc
    rate: 100.0                   # Hz: the SDK's default command rate (T = 0.01 s)
    duration: 0.0                 # s; 0 = the experiment's
    # /robot/joint_states carries the head, both arms and the grippers, in any order: the
    # controller picks these seven by name.
    joint_names: [right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
    joint_states_topic: /robot/joint_states
    command_topic: /robot/limb/right/joint_command
    command_format: baxter        # baxter_core_msgs/JointCommand, mode VELOCITY_MODE (2)
    trigger: timer
    use_sim_time: false           # the robot's stamps are wall-clock time: keep the clocks synced
    # Motion starts only on the ~/start service call: nothing moves when the node comes up.
    auto_start: false
    # 5 periods = 50 ms without a fresh joint state -> zero velocity (the robot itself holds
    # after 0.2 s without commands).
    stale_timeout_periods: 5.0
    # Timer wake-ups under SCHED_FIFO: on a busy PC a normal-priority timer loses periods.
    # Needs CAP_SYS_NICE or an rtprio limit for the user (a warning, and normal scheduling, otherwise).
    realtime_priority: 50
    exit_on_finish: true
    # The servo feed-forward models the sim's velocity servos (sim.kv, sim.armature), not the
    # firmware's: off here until a measured step response gives its gain.
    servo_feedforward: 0.0
    # The thesis' gains at their per-period rule: `auto` would retune them for 100 Hz (half the
    # error a period, the feed-forward on), which nobody has measured on the robot's delays.
    tuning.profile: thesis
