<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>copad_predictor</name>
  <version>0.1.0</version>
  <description>CoPAD trajectory prediction: PyTorch model, training/evaluation tools and the copad_predictor node.</description>
  <maintainer email="copad-dev@example.org">CoPAD developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>copad_msgs</exec_depend>
  <exec_depend>copad_dataset</exec_depend>
  <exec_depend>copad_fusion</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
