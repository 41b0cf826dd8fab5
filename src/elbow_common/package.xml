<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_common</name>
  <version>0.2.0</version>
  <description>Node plumbing every elbow node shares: declared parameters with ranges and their files, diagnostics, QoS, stamp checks, the single-source rule, the 1 kHz wire format, real-time scheduling, the Fast DDS profile and the one main/spin loop.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>elbow_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
