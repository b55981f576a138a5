"""culvert-vision's ROS 2 executables for a colcon workspace (see ``nodes``)."""
