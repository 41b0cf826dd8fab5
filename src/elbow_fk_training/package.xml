<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_fk_training</name>
  <version>0.2.0</version>
  <description>Training of the elbow's neural forward kinematics with torch (Levenberg-Marquardt, the paper's cascade-forward network), its ONNX export, the study of the paper's Tables 1-3 and the accuracy/speed benchmark of every FK method. Needs torch; fk_node does not.</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>elbow_fk</exec_depend>
  <exec_depend>elbow_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <!-- onnx has no rosdep key (rosdistro rosdep/python.yaml, Dec 2026): it comes from
       requirements.txt, pinned; a key here would make `rosdep install` fail -->
  <exec_depend>python3-onnxruntime-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
