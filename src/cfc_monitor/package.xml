<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cfc_monitor</name>
  <version>0.1.0</version>
  <description>The formation monitor node: potential energy, free-length errors and visualization markers.</description>
  <maintainer email="dev@cfc.invalid">cfc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>cfc_msgs</exec_depend>
  <exec_depend>cfc_core</exec_depend>
  <exec_depend>cfc_common</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
