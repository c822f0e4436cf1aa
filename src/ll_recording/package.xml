<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_recording</name>
  <version>0.2.0</version>
  <description>Recording and replay of CephaloBot runs: rosbag2 (MCAP) writer, reader and recovery, the recorder, replay and recover_bag executables</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ll_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
