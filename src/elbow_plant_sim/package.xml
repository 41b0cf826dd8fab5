<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_plant_sim</name>
  <version>0.2.0</version>
  <description>Hydraulic plant of the elbow prosthesis (paper Eq. 6-10; no ROS import) and plant_sim_node, the simulated arm behind the same driver node a hardware driver uses.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>elbow_msgs</exec_depend>
  <exec_depend>elbow_common</exec_depend>
  <exec_depend>elbow_driver</exec_depend>
  <exec_depend>elbow_fk</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
