<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctr_control</name>
  <version>0.1.0</version>
  <description>Mode I / mode II resolved-rate control, teleop mapping and safety supervisor; the 1 kHz controller and teleop nodes.</description>
  <maintainer email="ctr-stent@example.org">ctr-stent developers</maintainer>
  <license>Apache-2.0</license>

  <build_depend>pybind11-dev</build_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pygame</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ctr_common</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ctr_msgs</exec_depend>
  <exec_depend>ctr_kinematics</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
