"""ROS 2 adapters (extra ``[ros2]``): the inspection stack as rclpy nodes and actions.

Thin adapters at the rim: nothing in ``geometry``, ``planning``, ``perception`` or ``mission``
imports ROS, and the mission runner runs over ROS unchanged, through the hardware Protocols.

- :mod:`.bridge` -- :class:`~.bridge.SimBridge` exposes ANY ``mission.hardware.Robot`` (the
  simulator's) on the graph: camera-1 RGB ``rgb8`` + depth ``32FC1`` + ``CameraInfo``, camera-2
  image, ``nav_msgs/Odometry``, ``sensor_msgs/JointState``, ``/clock`` (``rosgraph_msgs/Clock``,
  simulated time); it obeys ``MoveAxial`` goals, a ``trajectory_msgs/JointTrajectory`` on the
  gimbal's two joints, ``std_srvs/SetBool`` lights, ``std_srvs/Trigger`` captures and
  ``sim/sleep`` (``std_msgs/Float64``: let simulated time pass).
- :mod:`.devices` -- ``RosAxialBase``, ``RosPanTilt``, ``RosCamera1``, ``RosCamera2``,
  ``RosLights``, ``RosClock`` and :func:`~.devices.make_ros_robot`: the Protocols over the
  graph, blocking until the robot has done what it was asked, odometry republished into the
  culvert frame (``culvert/odom``).
- :mod:`.inspection` -- the inspection node: the mission's steps as actions
  (``InspectWaypoint``, ``VisitViewpoint``) with feedback and cancel, ROIs and viewpoints as
  ``visualization_msgs/MarkerArray``, findings as JSON on ``std_msgs/String``, parameters for
  rig, proposer and planner.
- :mod:`.sim_mission` -- ``culvert-vision ros2 sim-mission`` / ``ros2 inspect`` / ``ros2
  bridge``: the nodes in one process (or two) and a mission executive sending one
  ``InspectWaypoint`` goal per waypoint.
- :mod:`.drivers` -- clients of the vendors' drivers (ZED, Spinnaker, joint_trajectory_controller,
  spot_ros2) implementing the same Protocols, named by a robot profile; :mod:`.driver_sim`
  serves exactly those interfaces from the simulator (``ros2 bridge --profile``).
- :mod:`.build_interfaces` -- builds the interface packages (ours, and upstream's
  ``control_msgs``/``spot_msgs`` subsets) from this package's own files.

Why custom action interfaces, built at install time, and not standard types: no package on
PyPI carries a usable action type (no ``example_interfaces``, ``control_msgs`` or
``nav2_msgs``; ``test_msgs`` is a test fixture), and emulating actions with topics and
``std_srvs`` would lose what robot teams expect of them: ``ros2 action`` tooling, typed goals,
feedback, cancel and goal status. Three small ``.action`` files (``InspectWaypoint``,
``VisitViewpoint``, ``MoveAxial``) in ``ros2/interfaces/culvert_vision_interfaces`` are
generated with plain CMake and the rosidl generators the extra installs from PyPI, once per
environment (about 20 s, on first use or ``culvert-vision ros2 build-interfaces``), into the
environment's own prefix, so they load exactly like the ROS wheels. The one fragility of those
wheels (exported CMake targets naming the build machine's Python include paths) is corrected
in the build (``interfaces/pypi_wheels.cmake``), without touching the installed wheels.
Everything the robot side needs besides ``MoveAxial`` is a standard message or service, so a
robot driver written in C++ or another language needs only that one action definition.

Nothing here runs at import time; importing this package does not import rclpy.
"""
