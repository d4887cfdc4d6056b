<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cfc_sweep</name>
  <version>0.1.0</version>
  <description>Sweeps and tuning of cfc experiments (cfc-sweep, cfc-tune): many runs on this machine or a Dask distributed cluster, their results table and figures.</description>
  <maintainer email="dev@cfc.invalid">cfc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cfc_bringup</exec_depend>
  <exec_depend>cfc_core</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
