# A Spot with a ZED 2i, a Blackfly S close-up camera on a ros2_control pan-tilt, on the vendors'
# own ROS 2 drivers with their default names. A field team edits names here, never in code:
# every topic, service, action, parameter, joint and frame the mission uses is below (relative
# names are under the device's node or namespace; a leading / makes a name absolute).
name: spot-ros2-zed-flir
description: >-
  spot_ros2 (no spot_name), zed-ros2-wrapper >= 5.1 (camera_name zed), spinnaker_camera_driver
  (node flir_camera, software trigger), joint_trajectory_controller gimbal_trajectory_controller.
clock: ros2   # the graph's: a simulator's /clock when one is published, else the system's
devices:
  base:
    backend: spot-ros2   # bdaiinstitute/spot_ros2
    spot_name: ""        # empty: claim, power_on, stand, stop, trajectory, odometry at the root
    claim: claim
    power_on: power_on
    stand: stand
    stop: stop
    trajectory: trajectory       # spot_msgs/action/Trajectory, goals in body
    odometry: odometry           # nav_msgs/Odometry odom -> body (preferred_odom_frame: odom)
    body_frame: body             # spot_ros2 aborts any other frame
    culvert_odometry: /culvert/odom   # odometry republished into the culvert frame
    culvert_frame: culvert
    speed_m_s: null              # null: the rig's base speed
    precise_positioning: true
    position_tolerance_m: 0.03
    lateral_tolerance_m: 0.05
    stall_s: 4.0                 # a goal under which odometry does not move: stop, fault
  pan_tilt:
    backend: jtc         # ros2_control joint_trajectory_controller
    action: /gimbal_trajectory_controller/follow_joint_trajectory
    joint_states: /joint_states
    joints: [gimbal_pan_joint, gimbal_tilt_joint]   # pan, tilt
    goal_time_tolerance_s: 1.0
    goal_tolerance_rad: null     # null: the controller's configured goal tolerance
    reached_tolerance_rad: 0.01  # /joint_states further than this from the goal: a fault
  camera1:
    backend: zed-ros2    # stereolabs/zed-ros2-wrapper
    node: /zed/zed_node
    names: "5.1"         # "4.x" for wrappers before 5.1 (rgb/image_rect_color)
    reliability: reliable   # the wrapper publishes reliable (qos_reliability: 1): a 3.7 MB
                            # colour frame and its depth arrive whole or are re-sent
    stale_after_s: 3.0
    intrinsics_tolerance: 0.01
  camera2:
    backend: spinnaker-ros2   # ros-drivers/flir_camera_driver
    node: /flir_camera
    image: image_raw
    camera_info: camera_info
    trigger: software    # needs trigger_software in the driver's parameter file (README)
    trigger_timeout_s: 5.0
    reliability: reliable   # a triggered close-up is never lost to best effort: a 15 MB frame
                            # is ~230 UDP fragments, one lost loses it (image_transport's
                            # publisher is reliable, keep-last; pre-flight checks it matches)
    exposure_us: null    # a number: exposure_auto Off, then exposure_time
    gain_db: null
  lights:
    backend: none        # the robot's lights are not switched by the mission
# How frames travel (Fast DDS; `ros2 inspect` and `ros2 bridge` write a profiles file and set
# FASTDDS_DEFAULT_PROFILES_FILE unless you set your own). shm: driver and mission on one host
# (the robot's computer): shared memory, segments sized for the rig's frames (the default
# 512 kB overflows; data sharing needs bounded types, sensor_msgs/Image is not). udp: a driver
# on another computer: socket buffers of several frames, capped by the kernel's
# net.core.rmem_max (pre-flight says the sysctl to run when it is too small). The drivers'
# own processes need the same file: export FASTDDS_DEFAULT_PROFILES_FILE in their launch.
transport:
  kind: shm
  segment_mb: null       # null: 4 frames of the largest camera (4 x 15 MB) plus 1 MB
  socket_buffer_mb: null # udp: null: the same
# How the mission joins the drivers' graph (optional; the defaults, in wall seconds):
# graph:
#   discovery_timeout_s: 20.0   # for each driver to appear (its service, action or topic)
#   match_settle_s: 0.5         # after discovering a server, before the first request
#   clock_probe_s: 10.0         # to look for a /clock publisher (clock: ros2)
safety:                  # thresholds of the safety checks (null: not checked)
  min_battery_percent: null
  max_step_m: null
  max_slip_m: null
