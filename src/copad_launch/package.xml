<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>copad_launch</name>
  <version>0.1.0</version>
  <description>copad-launch: starts the CoPAD nodes as supervised child processes (ROS launch file included).</description>
  <maintainer email="copad-dev@example.org">CoPAD developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>copad_msgs_py</exec_depend>
  <exec_depend>copad_fusion</exec_depend>
  <exec_depend>copad_predictor</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
