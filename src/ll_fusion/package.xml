<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_fusion</name>
  <version>0.2.0</version>
  <description>Lateral-line fusion: 18 differential pressures to the hydrodynamic wrench on the hull (Fourier modes, axial fit, eq. 12)</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ll_description</exec_depend>
  <exec_depend>ll_common</exec_depend>
  <exec_depend>ll_sensors</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
