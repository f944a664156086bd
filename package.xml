<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>baxter_ctc</name>
  <version>0.1.0</version>
  <description>
    Trajectory tracking with a constrained redundant manipulator: a MuJoCo
    Baxter simulator, a computed-torque tracking controller with joint and
    torque limits, and a recorder that writes each experiment's bag and report.
  </description>
  <maintainer email="dev@baxter-ctc.org">baxter_ctc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
