<?xml version="1.0"?>
<package format="3">
  <name>spot_msgs</name>
  <version>0.0.0</version>
  <description>
    The subset of spot_msgs that culvert-vision needs to walk a Spot through spot_ros2: the
    Trajectory action, verbatim from bdaiinstitute/spot_ros2 (see UPSTREAM.md), under its own
    name so the type matches the driver's on the wire.
  </description>
  <maintainer email="engineering@theaiinstitute.com">AI Institute</maintainer>
  <license>MIT</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>action_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
