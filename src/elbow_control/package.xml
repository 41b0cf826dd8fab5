<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_control</name>
  <version>0.2.0</version>
  <description>The elbow's controller and references: the dual PID on the piston elongations (paper Fig. 4), its supervisor (modes, timeouts, latches, gentle return; no ROS import), the reference profiles and joint trajectories, and controller_node and reference_node.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>elbow_msgs</exec_depend>
  <exec_depend>elbow_common</exec_depend>
  <exec_depend>elbow_fk</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>elbow_driver</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
