cmake_minimum_required(VERSION 3.16)
project(copad_msgs)

# One interface package: the .msg files below are the single source of truth. rosidl turns them
# into the live ROS 2 interfaces; copad_msgs_py registers the very same files in a rosbags
# typestore for offline bag work.
find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

set(msg_files
  "msg/Track.msg"
  "msg/TrackArray.msg"
  "msg/PredictedMode.msg"
  "msg/AgentPrediction.msg"
  "msg/PredictionArray.msg"
  "msg/LaneSegment.msg"
  "msg/LaneMap.msg"
  "msg/TrafficLight.msg"
  "msg/TrafficLightArray.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

# The Python helper module (numpy conversions, rosbags typestore) ships beside the interfaces.
ament_python_install_package(copad_msgs_py)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
