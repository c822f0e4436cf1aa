<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_bringup</name>
  <version>0.2.0</version>
  <description>CephaloBot bringup: launch files (sim, replay, vehicle), the run configuration of each experiment keyed by node name, and a runner for the launch files where ros2 launch is not installed</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ll_description</exec_depend>
  <exec_depend>ll_common</exec_depend>
  <exec_depend>ll_sensors</exec_depend>
  <exec_depend>ll_sim</exec_depend>
  <exec_depend>ll_fusion</exec_depend>
  <exec_depend>ll_control</exec_depend>
  <exec_depend>ll_recording</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
