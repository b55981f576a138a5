<?xml version="1.0"?>
<package format="3">
  <name>control_msgs</name>
  <version>6.8.0</version>
  <description>
    The subset of control_msgs that culvert-vision needs to command a ros2_control
    joint_trajectory_controller: FollowJointTrajectory and the tolerance messages it uses,
    verbatim from ros-controls/control_msgs 6.8.0 (the Kilted and Rolling line) (see UPSTREAM.md), under its own name so the
    types match the controller's on the wire.
  </description>
  <maintainer email="bence.magyar.robotics@gmail.com">Bence Magyar</maintainer>
  <license>BSD-3-Clause</license>
  <url type="website">https://control.ros.org</url>
  <author email="sglaser@willowgarage.com">Stuart Glaser</author>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>action_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>trajectory_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
