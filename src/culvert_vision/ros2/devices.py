"""ROS-backed implementations of the hardware Protocols (:mod:`culvert_vision.mission.hardware`),
so the unchanged mission runner drives a robot over the ROS 2 graph.

Every call blocks (in the caller's thread, never in an executor callback) until the robot has
done what it was asked, as the Protocols require: a move until the ``MoveAxial`` action's
result, the gimbal until ``joint_states`` report the commanded angles, a capture until the
triggered images (and, in simulation, their ground truth) have arrived. With ``sim_time`` the
clock is ``/clock`` and ``sleep`` asks the simulator to let time pass (``sim/sleep``); after
each call the clock has caught up with the data it returned, so ``clock.now()`` is consistent
with it. Anything that does not answer within ``timeout_s`` wall seconds raises
:class:`~culvert_vision.mission.hardware.HardwareFault` (lost comms), naming the device.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from nav_msgs.msg import Odometry
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from culvert_vision.core.observation import Camera1Frame, Camera2Frame
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import HardwareFault, MoveResult, PanTiltCommand, Robot
from culvert_vision.ros2 import build_interfaces
from culvert_vision.ros2.convert import (
    camera_from_info,
    ccf_x_from_odometry,
    image_array,
    odometry_msg,
    pan_tilt_from_joint_state,
    time_key,
    to_time,
    trajectory_msg,
    truth_from_json,
)
from culvert_vision.ros2.graph import Waiter, wait_discovered, wait_future
from culvert_vision.ros2.names import RosNames
from culvert_vision.ros2.qos import latched, reliable

_KEEP = 4  # captures kept per topic while waiting for their partners


@dataclass(frozen=True)
class RosRobotConfig:
    """How the ROS devices talk to the robot (or the simulator bridge)."""

    names: RosNames = field(default_factory=RosNames)
    sim_time: bool = True  # clock = /clock; sleep asks the simulator (sim/sleep)
    timeout_s: float = 30.0  # wall seconds for any one exchange before a HardwareFault
    pan_tilt_tolerance_rad: float = 1e-4
    odom_origin_x_m: float = 0.0  # the culvert frame's origin on the odom frame's axis
    odom_yaw_rad: float = 0.0  # the culvert axis's direction in the odom frame
    expect_truth: bool = False  # attach simulator ground truth to frames (sim only)
    light_param_node: str | None = "culvert_sim_bridge"  # holds inspection_light_level
    match_settle_s: float = 0.5  # wall pause after discovering a server (see RosLink.ready)
    # odometry that confirms a finished move: within this of the move's result (a simulator
    # reports exactly; a real base's odometry keeps moving by its noise)
    odom_match_tolerance_m: float = 1e-6


class RosLink:
    """One node's subscriptions, clients and publishers for the robot, and the latest data."""

    def __init__(self, node: Node, rig: Rig, config: RosRobotConfig | None = None) -> None:
        self.node, self.rig = node, rig
        self.cfg = config or RosRobotConfig()
        n = self.cfg.names
        self.w = Waiter()
        self._ready: set[int] = set()
        self.group = ReentrantCallbackGroup()
        g = self.group
        self.clock_ns: int | None = None
        self.odom: Odometry | None = None
        self.joints: JointState | None = None
        self.images: dict[str, OrderedDict[int, Any]] = {
            k: OrderedDict()
            for k in ("rgb1", "depth1", "info1", "truth1", "img2", "info2", "truth2")
        }
        q1, q2 = latched(1), latched(2)
        # publishers before subscriptions: a latched message may arrive at once
        self.pub_ccf_odom = node.create_publisher(Odometry, n.culvert_odom, q1)
        self.pub_traj = node.create_publisher(JointTrajectory, n.gimbal_trajectory, reliable())
        self.pub_sleep = node.create_publisher(Float64, n.sim_sleep, reliable())
        self.subs: dict[str, Any] = {}
        node.create_subscription(Clock, n.clock, self._on_clock, q1, callback_group=g)
        node.create_subscription(Odometry, n.odom, self._on_odom, q1, callback_group=g)
        node.create_subscription(JointState, n.joint_states, self._on_joints, q1, callback_group=g)
        for key, typ, topic in (
            ("rgb1", Image, n.camera1_rgb),
            ("depth1", Image, n.camera1_depth),
            ("info1", CameraInfo, n.camera1_info),
            ("img2", Image, n.camera2_image),
            ("info2", CameraInfo, n.camera2_info),
        ):
            self.subs[key] = node.create_subscription(
                typ, topic, self._keeper(key), q2, callback_group=g
            )
        if self.cfg.expect_truth:
            for key, topic in (("truth1", n.camera1_truth), ("truth2", n.camera2_truth)):
                self.subs[key] = node.create_subscription(
                    String, topic, self._truth(key), q2, callback_group=g
                )
        self.cli_trigger1: Any = node.create_client(Trigger, n.camera1_trigger, callback_group=g)
        self.cli_trigger2: Any = node.create_client(Trigger, n.camera2_trigger, callback_group=g)
        self.cli_flood: Any = node.create_client(SetBool, n.flood_light, callback_group=g)
        self.cli_inspection: Any = node.create_client(SetBool, n.inspection_light, callback_group=g)
        self.cli_stop: Any = node.create_client(Trigger, n.base_stop, callback_group=g)
        self.cli_params: Any = (
            node.create_client(
                SetParameters, f"/{self.cfg.light_param_node}/set_parameters", callback_group=g
            )
            if self.cfg.light_param_node
            else None
        )
        actions = build_interfaces.load_actions()
        self.MoveAxial = actions.MoveAxial
        self.move_client: Any = ActionClient(
            node, actions.MoveAxial, n.move_axial, callback_group=g
        )

    # -- callbacks (executor threads) --------------------------------------------------------------
    def _on_clock(self, msg: Clock) -> None:
        with self.w.cond:
            self.clock_ns = time_key(msg.clock)
            self.w.cond.notify_all()

    def _on_odom(self, msg: Odometry) -> None:
        with self.w.cond:
            self.odom = msg
            self.w.cond.notify_all()
        x = ccf_x_from_odometry(msg, self.cfg.odom_origin_x_m, self.cfg.odom_yaw_rad)
        n = self.cfg.names
        self.pub_ccf_odom.publish(odometry_msg(x, msg.header.stamp, n.ccf_frame, n.base_frame))

    def _on_joints(self, msg: JointState) -> None:
        with self.w.cond:
            self.joints = msg
            self.w.cond.notify_all()

    def _store(self, key: str, stamp_ns: int, value: Any) -> None:
        with self.w.cond:
            d = self.images[key]
            d[stamp_ns] = value
            while len(d) > _KEEP:
                d.popitem(last=False)
            self.w.cond.notify_all()

    def _keeper(self, key: str) -> Any:
        return lambda msg: self._store(key, time_key(msg.header.stamp), msg)

    def _truth(self, key: str) -> Any:
        def cb(msg: String) -> None:
            stamp_ns, truth = truth_from_json(msg.data)
            self._store(key, stamp_ns, truth)

        return cb

    # -- helpers for the devices (caller's thread) -------------------------------------------------
    def wait(self, predicate: Any, device: str, what: str, timeout_s: float | None = None) -> Any:
        try:
            return self.w.wait_for(predicate, timeout_s or self.cfg.timeout_s, what)
        except TimeoutError as exc:
            raise HardwareFault(device, str(exc)) from None

    def ready(self, client: Any, device: str, what: str) -> None:
        """Wait until a service (or action server) is discovered, then once per client let
        the DDS endpoints finish matching: rmw_fastrtps drops a response whose reader the
        server has not matched within 100 ms, which happens under load right after discovery."""
        if id(client) in self._ready:
            return
        if not wait_discovered(client, self.cfg.timeout_s):
            name = getattr(client, "srv_name", None) or getattr(client, "_action_name", "?")
            raise HardwareFault(device, f"{name} is not available ({what})")
        time.sleep(self.cfg.match_settle_s)
        self._ready.add(id(client))

    def matched(self, entities: list[Any], device: str, what: str) -> None:
        """Until every publisher has a matched subscriber and every subscription a matched
        publisher: a command published before the robot's subscription matched is lost."""

        def ok() -> bool:
            for e in entities:
                count = getattr(e, "get_subscription_count", None) or e.get_publisher_count
                if count() < 1:
                    return False
            return True

        self.wait(ok, device, what)

    def ready_all(self) -> None:
        """Discover every server of the robot, then settle once (see :meth:`ready`)."""
        clients = [self.move_client, self.cli_trigger1, self.cli_trigger2, self.cli_flood]
        clients += [self.cli_inspection, self.cli_stop]
        for cl in clients:
            if not wait_discovered(cl, self.cfg.timeout_s):
                name = getattr(cl, "srv_name", None) or getattr(cl, "_action_name", "?")
                raise HardwareFault("robot", f"{name} is not available")
        time.sleep(self.cfg.match_settle_s)
        self._ready.update(id(cl) for cl in clients)

    def call(self, client: Any, request: Any, device: str, what: str) -> Any:
        self.ready(client, device, what)
        try:
            return wait_future(client.call_async(request), self.cfg.timeout_s, what)
        except TimeoutError as exc:
            raise HardwareFault(device, str(exc)) from None

    def wait_clock(self, t_ns: int, device: str) -> None:
        """With sim time: until /clock has reached ``t_ns`` (the data's stamp)."""
        if self.cfg.sim_time:
            self.wait(
                lambda: self.clock_ns is not None and self.clock_ns >= t_ns,
                device,
                f"/clock to reach {t_ns * 1e-9:.3f} s",
            )

    def pose_x(self) -> float | None:
        with self.w.cond:
            m = self.odom
        if m is None:
            return None
        return ccf_x_from_odometry(m, self.cfg.odom_origin_x_m, self.cfg.odom_yaw_rad)


class _RosDevice:
    name = "device"

    def __init__(self, link: RosLink) -> None:
        self.link = link
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def disconnect(self) -> None:
        self._connected = False

    def _require(self) -> None:
        if not self._connected:
            raise HardwareFault(self.name, "not connected: call connect() first")


class RosClock:
    """Mission time from the graph: ``/clock`` with sim time, else the node's (wall) clock."""

    def __init__(self, link: RosLink) -> None:
        self.link = link

    @property
    def simulated(self) -> bool:
        return self.link.cfg.sim_time

    def connect(self) -> None:
        if self.simulated:
            self.link.wait(lambda: self.link.clock_ns is not None, "clock", "the first /clock")
            self.link.matched(
                [self.link.pub_sleep], "clock", "the simulator's sim/sleep subscriber"
            )

    def now(self) -> float:
        if not self.simulated:
            return self.link.node.get_clock().now().nanoseconds * 1e-9
        if self.link.clock_ns is None:
            self.connect()
        assert self.link.clock_ns is not None
        return self.link.clock_ns * 1e-9

    def sleep(self, seconds: float) -> None:
        if seconds < 0 or not math.isfinite(seconds):
            raise ValueError(f"cannot sleep {seconds} s")
        if not self.simulated:
            time.sleep(seconds)
            return
        if seconds <= 0:
            return
        start = self.link.clock_ns
        assert start is not None, "connect the clock first"
        target = start + round(seconds * 1e9)
        self.link.pub_sleep.publish(Float64(data=float(seconds)))
        # 1 ns slack: the simulator adds the exact float, /clock rounds to the nanosecond
        self.link.wait_clock(target - 1, "clock")


class RosAxialBase(_RosDevice):
    name = "base"

    def connect(self) -> None:
        self.link.ready(self.link.move_client, self.name, "the MoveAxial action server")
        self.link.wait(lambda: self.link.odom is not None, self.name, "the first odometry")
        self._connected = True

    def move_to(self, x_m: float) -> MoveResult:
        self._require()
        lk = self.link
        goal = lk.MoveAxial.Goal(x_m=float(x_m))
        try:
            gh = wait_future(lk.move_client.send_goal_async(goal), lk.cfg.timeout_s, "goal accept")
            if not gh.accepted:
                raise HardwareFault(self.name, f"move to x = {x_m:.3f} m was rejected")
            # A walk takes minutes on a robot: the result may take that long.
            res = wait_future(gh.get_result_async(), max(lk.cfg.timeout_s, 3600.0), "the move")
        except TimeoutError as exc:
            raise HardwareFault(self.name, str(exc)) from None
        r = res.result
        if not r.success:
            raise HardwareFault(self.name, r.message or f"move to x = {x_m:.3f} m failed")
        # pose_x() must say where the move ended once move_to has returned
        tol = lk.cfg.odom_match_tolerance_m

        def arrived() -> Odometry | None:
            x = lk.pose_x()
            return lk.odom if x is not None and abs(x - r.x_m) <= tol else None

        odom = lk.wait(
            arrived,
            self.name,
            f"odometry at x = {r.x_m:.3f} m",
        )
        lk.wait_clock(time_key(odom.header.stamp), self.name)
        return MoveResult(x_m=float(r.x_m), duration_s=float(r.duration_s))

    def pose_x(self) -> float:
        x = self.link.pose_x()
        if x is None:
            raise HardwareFault(self.name, "no odometry yet")
        return x

    def stop(self) -> None:
        if self.link.cli_stop.service_is_ready():
            with contextlib.suppress(Exception):  # best effort on a dead link
                wait_future(self.link.cli_stop.call_async(Trigger.Request()), 2.0, "stop")


class RosPanTilt(_RosDevice):
    name = "pan_tilt"

    @property
    def limits_rad(self) -> tuple[tuple[float, float], tuple[float, float]]:
        rig = self.link.rig
        return (tuple(rig.pan_limits_rad), tuple(rig.tilt_limits_rad))  # type: ignore[return-value]

    def connect(self) -> None:
        self.link.wait(lambda: self.link.joints is not None, self.name, "the first joint_states")
        self.link.matched([self.link.pub_traj], self.name, "the gimbal's trajectory subscriber")
        self._connected = True

    def _joint_values(self) -> tuple[float, float] | None:
        m = self.link.joints
        if m is None:
            return None
        n = self.link.cfg.names
        return pan_tilt_from_joint_state(m, (n.pan_joint, n.tilt_joint))

    def command(self, pan_rad: float, tilt_rad: float) -> PanTiltCommand:
        self._require()
        if not (math.isfinite(pan_rad) and math.isfinite(tilt_rad)):
            raise HardwareFault(
                self.name, f"pan and tilt must be finite, got ({pan_rad}, {tilt_rad})"
            )
        lk, n = self.link, self.link.cfg.names
        pan, tilt = lk.rig.clamp_pan_tilt(pan_rad, tilt_rad)  # the safety clamp, here too
        cur = self._joint_values() or (pan, tilt)
        swing = max(abs(pan - cur[0]), abs(tilt - cur[1]))
        t0 = RosClock(lk).now() if lk.cfg.sim_time else time.monotonic()
        stamp = to_time(t0) if lk.cfg.sim_time else lk.node.get_clock().now().to_msg()
        lk.pub_traj.publish(
            trajectory_msg((n.pan_joint, n.tilt_joint), pan, tilt, swing / lk.rig.slew_rad_s, stamp)
        )
        tol = lk.cfg.pan_tilt_tolerance_rad

        def reached() -> JointState | None:
            v = self._joint_values()
            if v is None or max(abs(v[0] - pan), abs(v[1] - tilt)) > tol:
                return None
            return lk.joints

        js = lk.wait(reached, self.name, f"the gimbal to reach ({pan:.4f}, {tilt:.4f}) rad")
        if lk.cfg.sim_time:
            t_ns = time_key(js.header.stamp)
            lk.wait_clock(t_ns, self.name)
            duration = max(0.0, t_ns * 1e-9 - t0)
        else:
            duration = time.monotonic() - t0
        return PanTiltCommand(float(pan_rad), float(tilt_rad), pan, tilt, duration)

    def read(self) -> tuple[float, float]:
        v = self._joint_values()
        if v is None:
            raise HardwareFault(self.name, "no joint_states yet")
        return v


class _RosCamera(_RosDevice):
    keys: tuple[str, ...] = ()
    trigger_attr = ""
    info_key = ""

    def connect(self) -> None:
        lk = self.link
        lk.ready(getattr(lk, self.trigger_attr), self.name, "the trigger service")
        subs = [lk.subs[k] for k in self.keys if not k.startswith("depth")]
        lk.matched(subs, self.name, "the camera's image publishers")
        self._connected = True

    def _capture_set(self) -> tuple[int, dict[str, Any], dict[str, Any]]:
        """Trigger one capture and wait for all of its messages (matched by stamp)."""
        self._require()
        lk = self.link
        resp = lk.call(getattr(lk, self.trigger_attr), Trigger.Request(), self.name, "a capture")
        if not resp.success:
            raise HardwareFault(self.name, resp.message or "capture failed")
        meta = json.loads(resp.message)
        key = int(meta["stamp_ns"])
        wanted = [k for k in self.keys if not (k.startswith("depth") and not meta.get("depth"))]
        if lk.cfg.expect_truth and meta.get("truth"):
            wanted.append("truth" + self.keys[0][-1])

        def complete() -> dict[str, Any] | None:
            if all(key in lk.images[k] for k in wanted):
                return {k: lk.images[k][key] for k in wanted}
            return None

        got = lk.wait(complete, self.name, f"the images of capture {key * 1e-9:.3f} s")
        lk.wait_clock(key, self.name)
        return key, got, meta

    @property
    def camera(self) -> PinholeCamera:
        d = self.link.images[self.info_key]
        if d:
            return camera_from_info(next(reversed(d.values())))
        return self._rig_camera()

    def _rig_camera(self) -> PinholeCamera:
        raise NotImplementedError


class RosCamera1(_RosCamera):
    name = "camera1"
    keys = ("rgb1", "depth1", "info1")
    trigger_attr = "cli_trigger1"
    info_key = "info1"

    def _rig_camera(self) -> PinholeCamera:
        return self.link.rig.camera1

    def capture(self) -> Camera1Frame:
        key, got, meta = self._capture_set()
        x = self.link.pose_x()
        if x is None:
            raise HardwareFault(self.name, "no odometry for the frame's pose")
        depth = image_array(got["depth1"]) if "depth1" in got else None
        return Camera1Frame(
            rgb=image_array(got["rgb1"]),
            depth=depth,
            camera=camera_from_info(got["info1"]),
            T_S_C1=self.link.rig.T_S_C1(x),
            x_m=x,
            stamp_s=_stamp_s(meta, key),
            truth=got.get("truth1"),
        )


class RosCamera2(_RosCamera):
    name = "camera2"
    keys = ("img2", "info2")
    trigger_attr = "cli_trigger2"
    info_key = "info2"

    def _rig_camera(self) -> PinholeCamera:
        return self.link.rig.camera2

    def capture(self) -> Camera2Frame:
        key, got, meta = self._capture_set()
        x = self.link.pose_x()
        m = self.link.joints
        if x is None or m is None:
            raise HardwareFault(self.name, "no odometry or joint_states for the close-up's pose")
        n = self.link.cfg.names
        pan, tilt = pan_tilt_from_joint_state(m, (n.pan_joint, n.tilt_joint))
        return Camera2Frame(
            rgb=image_array(got["img2"]),
            camera=camera_from_info(got["info2"]),
            pan_rad=pan,
            tilt_rad=tilt,
            x_m=x,
            T_S_C2=self.link.rig.T_S_C2(pan, tilt, x),
            stamp_s=_stamp_s(meta, key),
            truth=got.get("truth2"),
        )


class RosLights(_RosDevice):
    name = "lights"

    def __init__(self, link: RosLink) -> None:
        super().__init__(link)
        self._level: float | None = None

    def connect(self) -> None:
        for cl in (self.link.cli_flood, self.link.cli_inspection):
            self.link.ready(cl, self.name, "the light service")
        self._connected = True

    def _set(self, client: Any, on: bool, what: str) -> None:
        self._require()
        resp = self.link.call(client, SetBool.Request(data=bool(on)), self.name, what)
        if not resp.success:
            raise HardwareFault(self.name, resp.message or f"{what} failed")

    def set_flood(self, on: bool) -> None:
        self._set(self.link.cli_flood, on, "the flood light")

    def set_inspection(self, on: bool, level: float = 1.0) -> None:
        if not 0.0 <= level <= 1.0:
            raise ValueError(f"inspection light level must be in [0, 1], got {level}")
        lk = self.link
        if on and level != self._level and lk.cli_params is not None:
            req = SetParameters.Request()
            req.parameters = [
                Parameter(
                    lk.cfg.names.inspection_level_param, value=float(level)
                ).to_parameter_msg()
            ]
            resp = lk.call(lk.cli_params, req, self.name, "the inspection light level")
            if not all(r.successful for r in resp.results):
                raise HardwareFault(self.name, "; ".join(r.reason for r in resp.results))
            self._level = level
        self._set(lk.cli_inspection, on, "the inspection light")

    def all_off(self) -> None:
        for cl in (self.link.cli_flood, self.link.cli_inspection):
            if cl.service_is_ready():
                with contextlib.suppress(Exception):  # best effort on a dead link
                    wait_future(cl.call_async(SetBool.Request(data=False)), 2.0, "lights off")


def _stamp_s(meta: dict[str, Any], key_ns: int) -> float:
    """The capture's time: the exact float a driver reports (the bridge does), else the
    header stamp."""
    v = meta.get("stamp_s")
    return float(v) if isinstance(v, int | float) and round(v * 1e9) == key_ns else key_ns * 1e-9


def make_ros_robot(node: Node, rig: Rig, config: RosRobotConfig | None = None) -> Robot:
    """A :class:`Robot` whose devices talk to the robot (or the bridge) over ``node``."""
    link = RosLink(node, rig, config)
    clock = RosClock(link)
    robot = _RosRobot(
        base=RosAxialBase(link),
        pan_tilt=RosPanTilt(link),
        camera1=RosCamera1(link),
        camera2=RosCamera2(link),
        lights=RosLights(link),
        clock=clock,
    )
    robot.link = link
    return robot


@dataclass
class _RosRobot(Robot):
    link: RosLink | None = None

    def connect(self) -> None:
        assert isinstance(self.clock, RosClock) and self.link is not None
        self.clock.connect()
        self.link.ready_all()
        super().connect()
