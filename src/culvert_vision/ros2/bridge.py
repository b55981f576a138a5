"""The simulator bridge: any :class:`~culvert_vision.mission.hardware.Robot` exposed as a ROS 2
robot, so the inspection stack runs over the graph with no robot (or a Robot adapter that is
not ROS-native runs under ROS).

Out: camera-1 RGB (rgb8) + registered depth (32FC1, m) + CameraInfo, camera-2 image +
CameraInfo (captured on ``std_srvs/Trigger``), odometry, gimbal joint states, ``/clock``
(rosgraph_msgs/Clock, the robot's clock: simulated time carries over), and simulator ground
truth as JSON when the frames carry it. In: ``MoveAxial`` goals for the base, a
``trajectory_msgs/JointTrajectory`` on the gimbal's two joints, ``std_srvs/SetBool`` for the
lights (the inspection light's level is the parameter ``inspection_light_level``),
``std_srvs/Trigger`` to stop the base, and ``sim/sleep`` (std_msgs/Float64 seconds) to let
simulated time pass.

Every robot call runs in one mutually exclusive callback group: the Robot is used from one
thread at a time, as its protocols assume.
"""

from __future__ import annotations

import json
import threading
from typing import Any

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from culvert_vision.mission.hardware import HardwareFault, Robot
from culvert_vision.ros2 import build_interfaces
from culvert_vision.ros2.convert import (
    camera_info_msg,
    image_msg,
    joint_state_msg,
    odometry_msg,
    pan_tilt_from_trajectory,
    time_key,
    to_time,
    truth_json,
)
from culvert_vision.ros2.names import RosNames
from culvert_vision.ros2.qos import latched, reliable

BRIDGE_NODE = "culvert_sim_bridge"


class SimBridge:
    """Attach a Robot to ``node``. Call :meth:`start` (connects the robot and publishes its
    state) and :meth:`close` (safe state, disconnect)."""

    def __init__(
        self,
        node: Node,
        robot: Robot,
        *,
        names: RosNames | None = None,
        clock_hz: float = 10.0,
        publish_truth: bool = True,
    ) -> None:
        self.node, self.robot = node, robot
        self.n = names or RosNames()
        self.publish_truth = publish_truth
        self._group = MutuallyExclusiveCallbackGroup()
        self._timer_group = MutuallyExclusiveCallbackGroup()
        self._lock = threading.Lock()  # guards robot use from the clock timer
        self._joints = (self.n.pan_joint, self.n.tilt_joint)
        self.faults: list[str] = []
        if not node.has_parameter(self.n.inspection_level_param):
            node.declare_parameter(self.n.inspection_level_param, 1.0)
        self._level = float(node.get_parameter(self.n.inspection_level_param).value)
        node.add_on_set_parameters_callback(self._on_params)

        q1, q2 = latched(1), latched(2)
        self.pub_clock = node.create_publisher(Clock, self.n.clock, q1)
        self.pub_odom = node.create_publisher(Odometry, self.n.odom, q1)
        self.pub_joints = node.create_publisher(JointState, self.n.joint_states, q1)
        self.pub_rgb1 = node.create_publisher(Image, self.n.camera1_rgb, q2)
        self.pub_depth1 = node.create_publisher(Image, self.n.camera1_depth, q2)
        self.pub_info1 = node.create_publisher(CameraInfo, self.n.camera1_info, q2)
        self.pub_img2 = node.create_publisher(Image, self.n.camera2_image, q2)
        self.pub_info2 = node.create_publisher(CameraInfo, self.n.camera2_info, q2)
        self.pub_truth1 = node.create_publisher(String, self.n.camera1_truth, q2)
        self.pub_truth2 = node.create_publisher(String, self.n.camera2_truth, q2)

        g = self._group
        actions = build_interfaces.load_actions()
        self._MoveAxial = actions.MoveAxial
        self._move_server = ActionServer(
            node,
            actions.MoveAxial,
            self.n.move_axial,
            execute_callback=self._execute_move,
            goal_callback=lambda _g: GoalResponse.ACCEPT,
            cancel_callback=lambda _g: CancelResponse.REJECT,  # moves are atomic here
            callback_group=g,
        )
        node.create_subscription(
            JointTrajectory,
            self.n.gimbal_trajectory,
            self._on_trajectory,
            reliable(),
            callback_group=g,
        )
        node.create_subscription(
            Float64, self.n.sim_sleep, self._on_sleep, reliable(), callback_group=g
        )
        node.create_service(Trigger, self.n.camera1_trigger, self._trigger1, callback_group=g)
        node.create_service(Trigger, self.n.camera2_trigger, self._trigger2, callback_group=g)
        node.create_service(SetBool, self.n.flood_light, self._flood, callback_group=g)
        node.create_service(SetBool, self.n.inspection_light, self._inspection, callback_group=g)
        node.create_service(Trigger, self.n.base_stop, self._stop, callback_group=g)
        self._timer = (
            node.create_timer(1.0 / clock_hz, self._tick_clock, callback_group=self._timer_group)
            if clock_hz > 0
            else None
        )

    # -- life cycle ------------------------------------------------------------------------------
    def start(self) -> SimBridge:
        with self._lock:
            self.robot.connect()
            self._publish_state()
        return self

    def close(self) -> None:
        with self._lock:
            self.robot.safe_state()
            self.robot.disconnect()

    # -- state -----------------------------------------------------------------------------------
    def _stamp(self) -> Any:
        return to_time(self.robot.clock.now())

    def _publish_state(self) -> Any:
        """Clock first, then odometry and joints, all stamped with the robot's clock."""
        stamp = self._stamp()
        self.pub_clock.publish(Clock(clock=stamp))
        self.pub_odom.publish(
            odometry_msg(self.robot.base.pose_x(), stamp, self.n.odom_frame, self.n.base_frame)
        )
        pan, tilt = self.robot.pan_tilt.read()
        self.pub_joints.publish(joint_state_msg(self._joints, pan, tilt, stamp))
        return stamp

    def _tick_clock(self) -> None:
        # State is republished as a robot driver does (not only latched): a subscriber that
        # matched late, or missed the latched sample, still gets it within one period.
        if self._lock.acquire(blocking=False):
            try:
                if self.robot.base.is_connected:
                    self._publish_state()
            finally:
                self._lock.release()

    def _fault(self, exc: BaseException) -> str:
        # A robot's own errors (HardwareFault, bad input) are reported as they are; anything
        # else is a bug in the robot adapter, named as such so it is not mistaken for an e-stop.
        msg = (
            str(exc)
            if isinstance(exc, HardwareFault | ValueError)
            else (f"robot adapter error: {type(exc).__name__}: {exc}")
        )
        self.faults.append(msg)
        self.node.get_logger().error(msg)
        return msg

    # -- commands --------------------------------------------------------------------------------
    def _execute_move(self, goal_handle: Any) -> Any:
        result = self._MoveAxial.Result()
        x = float(goal_handle.request.x_m)
        try:
            with self._lock:
                r = self.robot.base.move_to(x)
                self._publish_state()
            result.success, result.x_m, result.duration_s = True, r.x_m, r.duration_s
            result.message = ""
            goal_handle.succeed()
        except Exception as exc:  # any robot error answers the caller; it never hangs it
            result.success, result.message = False, self._fault(exc)
            result.x_m, result.duration_s = float(self.robot.base.pose_x()), 0.0
            goal_handle.abort()
        return result

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            pan, tilt = pan_tilt_from_trajectory(msg, self._joints)
            with self._lock:
                self.robot.pan_tilt.command(pan, tilt)
                self._publish_state()
        except Exception as exc:  # any robot error answers the caller; it never hangs it
            self._fault(exc)

    def _on_sleep(self, msg: Float64) -> None:
        s = float(msg.data)
        if s > 0:
            with self._lock:
                self.robot.clock.sleep(s)
                self.pub_clock.publish(Clock(clock=self._stamp()))

    def _flood(self, req: Any, resp: Any) -> Any:
        return self._light(resp, lambda: self.robot.lights.set_flood(bool(req.data)))

    def _inspection(self, req: Any, resp: Any) -> Any:
        return self._light(
            resp, lambda: self.robot.lights.set_inspection(bool(req.data), self._level)
        )

    def _light(self, resp: Any, fn: Any) -> Any:
        try:
            with self._lock:
                fn()
            resp.success, resp.message = True, ""
        except Exception as exc:  # any robot error answers the caller; it never hangs it
            resp.success, resp.message = False, self._fault(exc)
        return resp

    def _stop(self, _req: Any, resp: Any) -> Any:
        try:
            with self._lock:
                self.robot.base.stop()
                self._publish_state()
            resp.success, resp.message = True, ""
        except Exception as exc:  # any robot error answers the caller; it never hangs it
            resp.success, resp.message = False, self._fault(exc)
        return resp

    def _on_params(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == self.n.inspection_level_param:
                v = float(p.value)
                if not 0.0 <= v <= 1.0:
                    return SetParametersResult(
                        successful=False, reason=f"{p.name} must be in [0, 1], got {v}"
                    )
                self._level = v
        return SetParametersResult(successful=True)

    # -- cameras ---------------------------------------------------------------------------------
    def _trigger1(self, _req: Any, resp: Any) -> Any:
        try:
            with self._lock:
                f = self.robot.camera1.capture()
                self._publish_state()
            stamp = to_time(f.stamp_s)
            fid = self.n.camera1_frame
            has_truth = self.publish_truth and f.truth is not None
            if f.depth is not None:
                self.pub_depth1.publish(image_msg(f.depth.astype("float32"), "32FC1", stamp, fid))
            if has_truth:
                assert f.truth is not None
                self.pub_truth1.publish(String(data=truth_json(f.truth, stamp)))
            self.pub_info1.publish(camera_info_msg(f.camera, stamp, fid))
            self.pub_rgb1.publish(image_msg(f.rgb, "rgb8", stamp, fid))
            resp.success = True
            resp.message = json.dumps(
                {
                    "stamp_ns": time_key(stamp),
                    "stamp_s": f.stamp_s,
                    "depth": f.depth is not None,
                    "truth": has_truth,
                }
            )
        except Exception as exc:  # any robot error answers the caller; it never hangs it
            resp.success, resp.message = False, self._fault(exc)
        return resp

    def _trigger2(self, _req: Any, resp: Any) -> Any:
        try:
            with self._lock:
                f = self.robot.camera2.capture()
                self._publish_state()
            stamp = to_time(f.stamp_s)
            fid = self.n.camera2_frame
            has_truth = self.publish_truth and f.truth is not None
            if has_truth:
                assert f.truth is not None
                self.pub_truth2.publish(String(data=truth_json(f.truth, stamp)))
            self.pub_info2.publish(camera_info_msg(f.camera, stamp, fid))
            self.pub_img2.publish(image_msg(f.rgb, "rgb8", stamp, fid))
            resp.success = True
            resp.message = json.dumps(
                {
                    "stamp_ns": time_key(stamp),
                    "stamp_s": f.stamp_s,
                    "depth": False,
                    "truth": has_truth,
                    "pan_rad": f.pan_rad,
                    "tilt_rad": f.tilt_rad,
                    "x_m": f.x_m,
                }
            )
        except Exception as exc:  # any robot error answers the caller; it never hangs it
            resp.success, resp.message = False, self._fault(exc)
        return resp
