<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>copad_testing</name>
  <version>0.1.0</version>
  <description>pytest plugin for integration-testing a stack against the CoPAD nodes.</description>
  <maintainer email="copad-dev@example.org">CoPAD developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>copad_msgs</exec_depend>
  <exec_depend>copad_launch</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
