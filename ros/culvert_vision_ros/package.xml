<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>culvert_vision_ros</name>
  <version>0.1.0</version>
  <description>
    culvert-vision's ROS 2 nodes for a colcon workspace: the inspection mission against the
    vendors' drivers (ros2 run culvert_vision_ros inspect), the simulator bridge and the
    driver-shaped simulator. The library itself is the culvert-vision Python package
    (pip install culvert-vision[ros2] into the interpreter the workspace uses).
  </description>
  <maintainer email="maintainers@culvert-vision.org">culvert-vision maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>culvert_vision_interfaces</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
