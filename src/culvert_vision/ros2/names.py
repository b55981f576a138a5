"""Topic, service, action, joint and frame names of the culvert-vision ROS 2 graph.

Relative names resolve in the node's namespace, so two robots run side by side under
``/robot1`` and ``/robot2``; ``/clock`` is absolute, as ROS 2 expects.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RosNames:
    # camera-1 (RGB-D, e.g. ZED 2i): RGB rgb8, registered z-depth 32FC1 (m), intrinsics
    camera1_rgb: str = "camera1/color/image_raw"
    camera1_depth: str = "camera1/depth/image_raw"
    camera1_info: str = "camera1/color/camera_info"
    camera1_trigger: str = "camera1/trigger"  # std_srvs/Trigger: capture one set now
    # camera-2 (close-up, e.g. Blackfly S on the pan-tilt)
    camera2_image: str = "camera2/image_raw"
    camera2_info: str = "camera2/camera_info"
    camera2_trigger: str = "camera2/trigger"
    # base: odometry in the robot's odom frame, republished into the culvert frame (CCF)
    odom: str = "odom"
    culvert_odom: str = "culvert/odom"
    move_axial: str = "base/move_axial"  # culvert_vision_interfaces/action/MoveAxial
    base_stop: str = "base/stop"  # std_srvs/Trigger
    # gimbal: trajectory_msgs/JointTrajectory in, sensor_msgs/JointState out
    gimbal_trajectory: str = "gimbal/joint_trajectory"
    joint_states: str = "joint_states"
    pan_joint: str = "gimbal_pan_joint"
    tilt_joint: str = "gimbal_tilt_joint"
    # lights: std_srvs/SetBool; the inspection light's level is the bridge parameter below
    flood_light: str = "lights/flood/set"
    inspection_light: str = "lights/inspection/set"
    inspection_level_param: str = "inspection_light_level"
    # simulated time: rosgraph_msgs/Clock on /clock; an event-driven simulator lets time pass
    # when asked on sim/sleep (std_msgs/Float64, seconds)
    clock: str = "/clock"
    sim_sleep: str = "sim/sleep"
    # simulator ground truth (std_msgs/String, JSON), absent on a robot
    camera1_truth: str = "sim/camera1/truth"
    camera2_truth: str = "sim/camera2/truth"
    # the inspection node's outputs and actions
    inspect_waypoint: str = "inspection/inspect_waypoint"
    visit_viewpoint: str = "inspection/visit_viewpoint"
    markers: str = "inspection/markers"  # visualization_msgs/MarkerArray
    findings: str = "inspection/findings"  # std_msgs/String, findings.json
    events: str = "inspection/events"  # std_msgs/String, one journal event (JSON) a message
    # frames
    odom_frame: str = "odom"
    ccf_frame: str = "culvert"
    base_frame: str = "base_link"
    camera1_frame: str = "camera1_color_optical_frame"
    camera2_frame: str = "camera2_optical_frame"
