<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctr_console</name>
  <version>0.1.0</version>
  <description>The operator's web console: live microscope view with the overlay, force gauge, modes, holds and faults, deadman-gated jogging; the console node.</description>
  <maintainer email="ctr-stent@example.org">ctr-stent developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-aiohttp</exec_depend>
  <exec_depend>python3-playwright</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ctr_common</exec_depend>
  <exec_depend>ctr_vision</exec_depend>
  <exec_depend>ctr_control</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ctr_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
