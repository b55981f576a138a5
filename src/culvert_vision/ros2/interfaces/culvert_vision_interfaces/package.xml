<?xml version="1.0"?>
<package format="3">
  <name>culvert_vision_interfaces</name>
  <version>0.1.0</version>
  <description>ROS 2 action interfaces of culvert-vision (inspect waypoint, visit viewpoint).</description>
  <maintainer email="maintainers@culvert-vision.org">culvert-vision maintainers</maintainer>
  <license>MIT</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>action_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
