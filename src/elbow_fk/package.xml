<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_fk</name>
  <version>0.2.0</version>
  <description>Kinematics of the elbow prosthesis (analytic inverse, exact forward), the neural forward kinematics exported to ONNX (the shipped models) and run with onnxruntime, and fk_node.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>elbow_msgs</exec_depend>
  <exec_depend>elbow_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-scipy</test_depend>
  <test_depend>python3-sympy</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <!-- onnx has no rosdep key (rosdistro rosdep/python.yaml, Dec 2026): it comes from
       requirements.txt, pinned; a key here would make `rosdep install` fail -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
