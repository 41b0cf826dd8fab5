<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_eval</name>
  <version>0.2.0</version>
  <description>Evaluation of the elbow loop without ROS: the offline closed loop (the same core classes, no DDS, faster than real time) and the tracking metrics and Fig. 12-like plots the main job and the tests use.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>elbow_common</exec_depend>
  <exec_depend>elbow_fk</exec_depend>
  <exec_depend>elbow_control</exec_depend>
  <exec_depend>elbow_plant_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
