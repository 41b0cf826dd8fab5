<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_description</name>
  <version>0.2.0</version>
  <description>The elbow as ROS tools see it: a URDF of the mechanism generated from the geometry file (installed as urdf/elbow.urdf; elbow_urdf prints it), and elbow_visualizer, which draws base, platform and pistons (coloured by duty cycle) as a visualization_msgs/MarkerArray in the base frame.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>elbow_msgs</exec_depend>
  <exec_depend>elbow_common</exec_depend>
  <exec_depend>elbow_fk</exec_depend>
  <exec_depend>elbow_plant_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>rcl_interfaces</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
