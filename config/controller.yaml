# Parameters of the controller node (baxter_ctc/nodes/controller_node.py).
#   ros2 run baxter_ctc controller_node --ros-args --params-file config/controller.yaml
# Every experiment setting is a parameter under its dotted name (the schema of
# config/experiments/*.yaml, see `baxter-ctc schema`); `experiment_file` gives the defaults and
# anything below overrides them. Invalid values and unknown keys stop the node with one line
# naming the key (exit code 2). Topic names are relative: `__ns:=/robot1` moves them all.
controller:
  ros__parameters:
    experiment_file: scleronomic  # a path, or preliminary | scleronomic | rheonomic
    method: sqp                   # kc | qp | sqp
    # Overrides of the experiment, by dotted name, for example:
    # methods.sqp.alpha: 0.77     # live: `ros2 param set /controller methods.sqp.alpha 0.5`
    # methods.kc.K_p: [2.5, 3.0, 3.75]
    # trajectory: '{type: thesis_4_9, amplitude: [0.015, 0.045, 0.03], period: 20.0}'
    # constraint_names: [elbow_point]
    # constraints.elbow_point.feedback_gain: 0.0
    rate: 0.0                     # Hz; 0 = 1/T of the method, otherwise T := 1/rate
    # auto: the thesis' gains at the method's own T; at a faster rate (100 Hz, 500 Hz, 1 kHz) the
    # gains for that rate: half the error closed a period, soft start, servo feed-forward (README)
    tuning.profile: auto          # | thesis | rate
    duration: 0.0                 # s; 0 = the experiment's
    joint_names: [right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
    joint_states_topic: joint_states
    command_topic: velocity_controller/commands
    command_format: float64_multi_array   # | joint_state | baxter (needs baxter_core_msgs)
    # timer: the method runs at the fixed rate on the ROS clock (real time, the real robot).
    # joint_state: one command per new joint state (lockstep sim; with use_sim_time: true).
    trigger: timer
    auto_start: true              # false: wait for `ros2 service call /controller/start std_srvs/srv/Trigger`
    stale_timeout_periods: 3.0    # a joint state older than this many periods: zero velocity (1..20, <= 1 s)
    joint_states_qos: reliable    # | sensor_data (best effort, for drivers that publish so)
    hold_on_conflict: true        # a second controller or joint-state source: hold until ~/resume
    # robot.max_acceleration: [10.0, 10.0, 10.0, 10.0, 20.0, 20.0, 20.0]  # rad/s^2, command-rate limit
    diagnostics_rate: 100.0       # Hz cap on desired/actual/error/manipulability/constraint topics; 0 = every step
    realtime_priority: 50         # SCHED_FIFO 1..99 (needs CAP_SYS_NICE or an rtprio limit); 0 = off
    exit_on_finish: true          # exit 0 after the end of the trajectory (and the hold commands)
    use_sim_time: false
