<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cfc_follower</name>
  <version>0.1.0</version>
  <description>The follower node: holds its place in the formation through linear springs, torsional springs and dampers.</description>
  <maintainer email="dev@cfc.invalid">cfc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>cfc_msgs</exec_depend>
  <exec_depend>cfc_core</exec_depend>
  <exec_depend>cfc_common</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
