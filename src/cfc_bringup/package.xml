<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cfc_bringup</name>
  <version>0.1.0</version>
  <description>Running cfc: the experiment, the orchestrator over DDS (cfc-run), the direct engine's run, the lockstep clock, the recorder, the node container, the matrix and the command-line tools.</description>
  <maintainer email="dev@cfc.invalid">cfc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>cfc_msgs</exec_depend>
  <exec_depend>cfc_core</exec_depend>
  <exec_depend>cfc_common</exec_depend>
  <exec_depend>cfc_bag</exec_depend>
  <exec_depend>cfc_analysis</exec_depend>
  <exec_depend>cfc_vehicle_sim</exec_depend>
  <exec_depend>cfc_leader</exec_depend>
  <exec_depend>cfc_follower</exec_depend>
  <exec_depend>cfc_monitor</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
