<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_sim</name>
  <version>0.2.0</version>
  <description>CephaloBot simulator: background flows (double gyre, Karman street), hull pressure model, 3-DOF dynamics with RK4, lockstep sim node and the module bus emulator</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ll_description</exec_depend>
  <exec_depend>ll_common</exec_depend>
  <exec_depend>ll_sensors</exec_depend>
  <exec_depend>ll_recording</exec_depend>
  <exec_depend>ll_thrusters</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-xarray</exec_depend>
  <exec_depend>python3-h5netcdf</exec_depend>
  <exec_depend>python3-pyproj</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
