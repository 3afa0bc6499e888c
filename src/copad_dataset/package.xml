<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>copad_dataset</name>
  <version>0.1.0</version>
  <description>DAIR-V2X-Seq (V2X-Seq-TFD) reader and writer, scene arrays, ROS-free.</description>
  <maintainer email="copad-dev@example.org">CoPAD developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
