<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_bringup</name>
  <version>0.2.0</version>
  <description>Brings the elbow graph up: its description (which nodes, in which processes, with which parameter files), the launch file, the real-time scheduling files of each deployment, elbow_container (several nodes in one process) and the launch tests.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>elbow_msgs</exec_depend>
  <exec_depend>elbow_common</exec_depend>
  <exec_depend>elbow_fk</exec_depend>
  <exec_depend>elbow_control</exec_depend>
  <exec_depend>elbow_plant_sim</exec_depend>
  <exec_depend>elbow_description</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>launch_testing</test_depend>
  <test_depend>launch_testing_ros</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>elbow_eval</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
