<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_experiment</name>
  <version>0.2.0</version>
  <description>The letter's experiment without ROS and through the node graph: the scenario, the offline and batched loop, the metrics, the assumption study, the graph runner, bag time series, the summary, table and figures, and the reproduce, report and compare commands</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ll_bringup</exec_depend>
  <exec_depend>ll_common</exec_depend>
  <exec_depend>ll_control</exec_depend>
  <exec_depend>ll_description</exec_depend>
  <exec_depend>ll_fusion</exec_depend>
  <exec_depend>ll_recording</exec_depend>
  <exec_depend>ll_sensors</exec_depend>
  <exec_depend>ll_sim</exec_depend>
  <exec_depend>ll_viz</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
