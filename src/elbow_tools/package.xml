<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_tools</name>
  <version>0.2.0</version>
  <description>Tools around the elbow graph: the `elbow` command (pip-stack stand-ins for ros2 run/launch/topic/bag record), the process manager, the graph observer, the MCAP recorder, the main job, the 1 kHz benchmark and ping-pong, and the hardware-driver conformance suite.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>elbow_msgs</exec_depend>
  <exec_depend>elbow_common</exec_depend>
  <exec_depend>elbow_bringup</exec_depend>
  <exec_depend>elbow_eval</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>elbow_control</exec_depend>
  <exec_depend>elbow_driver</exec_depend>
  <exec_depend>elbow_fk</exec_depend>
  <exec_depend>elbow_plant_sim</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- mcap has no rosdep key (rosdistro rosdep/python.yaml, Dec 2026): it comes from
       requirements.txt, pinned; a key here would make `rosdep install` fail -->

  <test_depend>python3-pytest</test_depend>
  <!-- the graph tests start the real nodes; the fixtures use these -->
  <test_depend>elbow_plant_sim</test_depend>
  <test_depend>elbow_control</test_depend>
  <test_depend>elbow_fk</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
