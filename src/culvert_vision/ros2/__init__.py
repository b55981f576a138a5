"""ROS 2 adapters (extra ``[ros2]``): the inspection stack as rclpy nodes and actions.

Placeholder docstring; the full design notes follow once the nodes land.
"""
