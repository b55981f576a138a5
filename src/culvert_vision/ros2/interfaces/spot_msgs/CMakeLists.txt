cmake_minimum_required(VERSION 3.21)
project(spot_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

# Only the Trajectory action (the full package needs bosdyn_* messages that PyPI lacks).
rosidl_generate_interfaces(${PROJECT_NAME}
  "action/Trajectory.action"
  DEPENDENCIES action_msgs builtin_interfaces geometry_msgs
)

ament_package()
