# Default parameters of the recorder node (baxter_ctc/nodes/recorder_node.py).
#   python -m baxter_ctc.nodes.recorder_node --ros-args --params-file config/recorder.yaml
# `recorder:` matches the node name; `/**:` (any node) works as well.
recorder:
  ros__parameters:
    # Bag directory to create (must not exist or be empty). '' means
    # bags/run_<YYYYmmdd_HHMMSS> relative to the working directory.
    bag_dir: ''
    # Topic names; relative ones resolve in the recorder's namespace. Types are
    # discovered from the graph; a topic is subscribed as soon as it has a
    # publisher, even if it appears late.
    topics:
      - joint_states
      - velocity_controller/commands
      # the robot model (robot_state_node): the bag shows the arm moving in Foxglove or RViz
      - tf
      - robot_description
      - desired_path
    # Also record every topic under controller_diagnostics_prefix, as it appears
    # (relative: a controller in the recorder's namespace).
    all_controller_diagnostics: true
    controller_diagnostics_prefix: controller/
    # MCAP chunk compression: 'none' or 'zstd'.
    compression: none
    # At most this much recording is lost if the recorder is killed hard (SIGKILL).
    flush_period_s: 0.25          # s, 0.01..60
    # How often the ROS graph is polled for new topics.
    discovery_period_s: 0.2       # s, 0.01..10
    # Messages waiting for the writer thread at most; more are dropped, counted and warned about.
    queue_size: 50000
    # SCHED_FIFO 1..99, below the controller's 50 and the sim's 40 (needs CAP_SYS_NICE or an
    # rtprio limit; a warning otherwise); 0 = normal scheduling.
    realtime_priority: 30
    # true: log times are sim time from /clock (set it when the sim publishes /clock).
    use_sim_time: false
