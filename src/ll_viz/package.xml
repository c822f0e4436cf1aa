<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_viz</name>
  <version>0.1.0</version>
  <description>CephaloBot's live view: the scene of a run (hull, modules coloured by pressure, wrench arrows, paths, frames) as visualization_msgs markers, and a Foxglove WebSocket server (foxglove-sdk) that forwards the graph's topics, live or from a replayed bag</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ll_description</exec_depend>
  <exec_depend>ll_common</exec_depend>
  <exec_depend>ll_recording</exec_depend>
  <exec_depend>ll_sensors</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
