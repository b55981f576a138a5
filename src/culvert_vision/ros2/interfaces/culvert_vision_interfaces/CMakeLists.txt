cmake_minimum_required(VERSION 3.21)
project(culvert_vision_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "action/InspectWaypoint.action"
  "action/VisitViewpoint.action"
  "action/MoveAxial.action"
  DEPENDENCIES action_msgs
)

ament_package()
