<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_devtools</name>
  <version>0.2.0</version>
  <description>Developer tools of the workspace: benchmarks, fault injection against the graph and its recordings, mutation testing of the cores, the generated documentation tables</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ll_experiment</exec_depend>
  <exec_depend>ll_sim</exec_depend>
  <exec_depend>ll_study</exec_depend>
  <exec_depend>ll_recording</exec_depend>
  <exec_depend>ll_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-cosmic-ray-pip</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>ll_bringup</exec_depend>
  <exec_depend>ll_control</exec_depend>
  <exec_depend>ll_description</exec_depend>
  <exec_depend>ll_thrusters</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ll_fusion</exec_depend>
  <exec_depend>ll_sensors</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-websockets-pip</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
