<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cfc_bag</name>
  <version>0.1.0</version>
  <description>Bags without ROS: the rosbag2 folder layout (metadata.yaml, MCAP), the writer, reading, checking and recovering a bag, and the message definitions stored in it.</description>
  <maintainer email="dev@cfc.invalid">cfc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cfc_common</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
