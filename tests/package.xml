<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>elbow_integration_tests</name>
  <version>0.2.0</version>
  <description>Tests of the whole elbow graph in real processes over Fast DDS: the main job, faults (kills, stalls, restarts, rogue publishers, emergency stops, loss), deployments, two hosts, security, and the timing tier (rates, latencies, detection times: figures, run on their own).</description>
  <maintainer email="elbow@example.com">elbow maintainers</maintainer>
  <license>Apache-2.0</license>

  <test_depend>elbow_msgs</test_depend>
  <test_depend>elbow_common</test_depend>
  <test_depend>elbow_fk</test_depend>
  <test_depend>elbow_control</test_depend>
  <test_depend>elbow_driver</test_depend>
  <test_depend>elbow_plant_sim</test_depend>
  <test_depend>elbow_bringup</test_depend>
  <test_depend>elbow_eval</test_depend>
  <test_depend>elbow_tools</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>ament_index_python</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>diagnostic_msgs</test_depend>
  <test_depend>launch_testing</test_depend>
  <test_depend>python3-numpy</test_depend>
  <test_depend>rclpy</test_depend>
  <test_depend>std_srvs</test_depend>
  <test_depend>trajectory_msgs</test_depend>
  <test_depend>launch</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
