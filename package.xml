<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>baxter_ctc</name>
  <version>0.1.0</version>
  <description>
    Trajectory tracking for Baxter's right arm as a constrained redundant
    manipulator: kinematic control (KC), QP and SQP methods that follow an
    end-effector path while holding holonomic constraints and the joint limits,
    on joint velocity commands. ROS 2 nodes for a MuJoCo simulation of the arm
    (or the real robot's interface), the controller, a rosbag2-compatible MCAP
    recorder and a robot model publisher (robot_description, TF, desired path),
    plus batch runs, sweeps, reports and benchmarks.
  </description>
  <!-- The project itself, through GitHub's no-reply address: there is no personal maintainer. -->
  <maintainer email="baxter-ctc@users.noreply.github.com">baxter_ctc</maintainer>
  <license file="LICENSE">Apache-2.0</license>

  <!-- ROS packages the nodes and tools import -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <!-- Optional: only the real robot's command format (command_format: baxter) imports it.
       Set BAXTER_CTC_REAL_ROBOT=1 for rosdep to install it. -->
  <exec_depend condition="$BAXTER_CTC_REAL_ROBOT == 1">baxter_core_msgs</exec_depend>
  <!-- the launch file (launch/baxter_ctc.launch.py) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python libraries with a rosdep key -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- pip-only (no rosdep key in rosdistro; requirements.txt pins them):
       mujoco, osqp, qpsolvers, mcap, mcap-ros2-support, distributed, pin-pink, mink, numba -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <!-- pip-only test dependency: rosbags -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
