<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ll_description</name>
  <version>0.2.0</version>
  <description>CephaloBot vehicle description: the one vehicle YAML (geometry, mass, lateral-line modules, thrusters), its loader and validation, the Fossen/REP-103 frames and the physical formulas shared by several packages</description>
  <maintainer email="cephalobot@example.com">CephaloBot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
