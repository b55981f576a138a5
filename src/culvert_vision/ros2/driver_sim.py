"""The driver-shaped simulator: the simulated robot served through exactly the interfaces of
the vendors' drivers that a robot profile names (``culvert-vision ros2 bridge --profile ...``),
so the field profile runs end to end with no robot.

* ZED (``zed-ros2-wrapper``): rectified colour (``bgra8``) and registered depth (``32FC1``, or
  ``16UC1`` mm with the node's ``depth.openni_depth_mode``) streamed with equal stamps, each
  with a ``camera_info``. No trigger.
* Spinnaker (``spinnaker_camera_driver``): ``image_raw`` (``bayer_rggb8`` by default) and
  ``camera_info``, streaming while ``trigger_mode`` is Off; the trigger parameters with
  Spinnaker's rule (``trigger_source``/``trigger_selector`` change only while ``trigger_mode``
  is Off) and the command parameter ``trigger_software`` (dynamic typing), whose frame comes
  ``trigger_delay_s`` later.
* ros2_control ``joint_trajectory_controller``: ``FollowJointTrajectory`` with its behaviour
  (invalid goals rejected with no code; URDF limits clamp; a goal tolerance turns a goal that
  ends at a limit into ``GOAL_TOLERANCE_VIOLATED``, without one it succeeds short) and
  ``/joint_states``.
* spot_ros2: ``claim``/``power_on``/``stand``/``stop``/``sit``/``release`` (``std_srvs/Trigger``),
  the ``trajectory`` action with its quirks (accepts every goal, refuses cancels, a frame other
  than ``body`` aborts at once, ``duration.sec <= 0`` aborts, a robot that is not claimed,
  powered or standing reports "Moving to goal" until the duration is over and then aborts with
  "timeout"; only whole seconds of the duration count), ``odometry`` (``odom`` -> ``body``)
  and the legs' ``joint_states``.

Time: a free-running simulated clock on ``/clock`` at ``rate`` simulated seconds per wall
second (a Gazebo-style simulator; the mission then runs on sim time). Faults for tests are the
parameters ``fault.*`` of the node ``culvert_driver_sim`` (settable while it runs, or with
``--fault name=value``); ``reset`` (``std_srvs/Trigger`` on that node) puts the robot back at
the start.
"""

from __future__ import annotations

import itertools
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger

from culvert_vision.errors import ConfigError
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import Robot
from culvert_vision.ros2 import build_interfaces
from culvert_vision.ros2.drivers.config import join_name
from culvert_vision.ros2.drivers.images import mosaic
from culvert_vision.ros2.drivers.planar import Pose2, wrap, yaw_of
from culvert_vision.ros2.drivers.profile import DriverProfile
from culvert_vision.ros2.graph import RosGraph

_LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
_SENSOR = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)


class _Renders1(Protocol):
    """The simulator's camera-1: renders at any odometry pose (``sim.robot.SimCamera1``)."""

    def render_at(self, x_odo: float) -> tuple[Any, float]: ...


class _Renders2(Protocol):
    def render_at(self, pan: float, tilt: float, x_odo: float) -> tuple[Any, float]: ...


SIM_NODE = "culvert_driver_sim"

#: fault parameter -> default (the parameters ``fault.<name>`` of the sim node)
FAULTS: dict[str, Any] = {
    "camera1_streaming": True,  # False: the ZED stops publishing
    "camera2_triggered_frames": True,  # False: software triggers are accepted, no frame comes
    "camera2_lose_fired": 0,  # N > 0: the next N fired frames are lost on the way
    "gimbal_reject_goals": False,  # True: the controller rejects every goal
    "gimbal_limit_scale": 1.0,  # URDF limits as a fraction of the rig's
    "spot_lease_lost": False,  # True: the robot is no longer claimed (the tablet took it)
    "die_at_goal": 0,  # N > 0: the process dies when the N-th trajectory goal arrives
    "camera1_stop_at_goal": 0,  # N > 0: the ZED stops streaming at the N-th trajectory goal
    "spot_lease_lost_at_goal": 0,  # N > 0: the lease is taken at the N-th trajectory goal
    "lateral_drift_per_m": 0.0,  # sideways error per metre walked (odometry sees it)
    # X > 0: when the robot walks past x = X m the driver restarts (once): its odometry begins
    # again at its origin, the robot's pose then, as spot_ros2's does after a reboot
    "odometry_reset_at_m": 0.0,
}

SPOT_LEGS = tuple(
    f"{leg}_{j}"
    for leg in ("front_left", "front_right", "rear_left", "rear_right")
    for j in ("hip_x", "hip_y", "knee")
)


@dataclass(frozen=True)
class DriverSimOptions:
    rate: float = 1.0  # simulated seconds per wall second
    clock_hz: float = 50.0  # wall Hz of /clock
    state_hz: float = 50.0  # wall Hz of odometry and joint_states
    stream_hz: float = 4.0  # wall Hz of the camera streams
    trigger_delay_s: float = 0.3  # simulated seconds from trigger_software to its frame
    camera1_encoding: str = "bgra8"
    camera2_encoding: str = "bayer_rggb8"
    openni_depth_mode: bool = False  # the ZED's depth in 16UC1 mm instead of 32FC1 m
    jtc_goal_tolerance_rad: float = 0.0  # the controller's default goal tolerance (0: none)
    stop_error_m: float = 0.004  # std of where the base stops around its goal
    # publish both cameras at the rig's own resolution (2448x2048, 1280x720) whatever the
    # render scale: the render is enlarged (nearest), so the frames carry a driver's bytes
    full_resolution: bool = False
    seed: int = 0
    faults: dict[str, Any] = field(default_factory=dict)

    def check(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"rate must be > 0, got {self.rate}")
        unknown = sorted(set(self.faults) - set(FAULTS))
        if unknown:
            raise ValueError(f"unknown fault(s) {unknown}; known: {sorted(FAULTS)}")
        for enc in (self.camera1_encoding, self.camera2_encoding):
            encode_colour(np.zeros((2, 2, 3), np.uint8), enc)  # a ValueError naming it


def parse_faults(items: list[str]) -> dict[str, Any]:
    """``["camera1_streaming=false", "die_at_goal=3"]`` as fault values of the types of
    :data:`FAULTS`; a wrong name or value is a ValueError naming it."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in FAULTS:
            raise ValueError(f"--fault {item!r}: use NAME=VALUE with NAME one of {sorted(FAULTS)}")
        default, t = FAULTS[name], text.strip().lower()
        try:
            if isinstance(default, bool):
                if t not in ("true", "false", "1", "0"):
                    raise ValueError(t)
                out[name] = t in ("true", "1")
            else:
                out[name] = type(default)(t)
        except ValueError:
            raise ValueError(f"--fault {item!r}: {name} takes a {type(default).__name__}") from None
    return out


class SimTime:
    """A free-running simulated clock: ``rate`` simulated seconds per wall second."""

    def __init__(self, rate: float, start_s: float = 0.0) -> None:
        self.rate, self._t0, self._w0 = rate, start_s, time.monotonic()

    def now(self) -> float:
        return self._t0 + self.rate * (time.monotonic() - self._w0)

    def msg(self, t: float | None = None) -> Time:
        ns = round((self.now() if t is None else t) * 1e9)
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def wait_until(self, t: float, stop: threading.Event | None = None) -> None:
        while (left := t - self.now()) > 0:
            if stop is not None and stop.is_set():
                return
            time.sleep(min(0.02, left / self.rate))


@dataclass
class _Segment:
    """A motion from ``a`` to ``b`` between simulated times ``t0`` and ``t1``."""

    a: tuple[float, ...]
    b: tuple[float, ...]
    t0: float
    t1: float

    def at(self, t: float) -> tuple[float, ...]:
        if t >= self.t1 or self.t1 <= self.t0:
            return self.b
        f = max(0.0, (t - self.t0) / (self.t1 - self.t0))
        return tuple(x + f * (y - x) for x, y in zip(self.a, self.b, strict=True))


def _info(cam: PinholeCamera, stamp: Time, frame: str) -> CameraInfo:
    m = CameraInfo()
    m.header.stamp, m.header.frame_id = stamp, frame
    m.width, m.height = cam.width, cam.height
    m.distortion_model = "rational_polynomial"  # the ZED's rectified stream: D = 0
    m.d = [0.0] * 8
    m.k = [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]
    m.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    m.p = [cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return m


def _image(a: np.ndarray, encoding: str, stamp: Time, frame: str) -> Image:
    a = np.ascontiguousarray(a)
    m = Image()
    m.header.stamp, m.header.frame_id = stamp, frame
    m.height, m.width = int(a.shape[0]), int(a.shape[1])
    m.encoding, m.is_bigendian = encoding, 0
    m.step = int(a.strides[0])
    m.data = a.tobytes()
    return m


def enlarge(a: np.ndarray, width: int, height: int) -> np.ndarray:
    """(h, w, ...) to (height, width, ...) by nearest neighbour (a rendered frame at the
    camera's full resolution: its bytes, not new detail)."""
    h, w = a.shape[:2]
    if (w, h) == (width, height):
        return a
    rows = (np.arange(height) * h // height).astype(np.intp)
    cols = (np.arange(width) * w // width).astype(np.intp)
    return np.ascontiguousarray(a[rows][:, cols])


def encode_colour(rgb: np.ndarray, encoding: str) -> np.ndarray:
    """RGB (H, W, 3) as a driver publishes it in ``encoding``."""
    if encoding == "rgb8":
        return rgb
    if encoding == "bgr8":
        return rgb[..., ::-1]
    if encoding == "bgra8":
        alpha = np.full((*rgb.shape[:2], 1), 255, np.uint8)
        return np.concatenate([rgb[..., ::-1], alpha], axis=2)
    if encoding == "mono8":
        return np.round(rgb @ np.array([0.299, 0.587, 0.114])).astype(np.uint8)
    if encoding.startswith("bayer_") and encoding.endswith("8"):
        return mosaic(rgb, encoding[len("bayer_") : -1])
    raise ValueError(
        f"the simulator cannot publish {encoding!r}: rgb8, bgr8, bgra8, mono8 or bayer_*8"
    )


def _node_path(full: str) -> tuple[str, str]:
    """('/zed', 'zed_node') of '/zed/zed_node'."""
    parts = full.strip("/").split("/")
    return ("/" + "/".join(parts[:-1]) if len(parts) > 1 else "/"), parts[-1]


def _relative(p: Pose2, origin: Pose2) -> Pose2:
    """World pose ``p`` in a frame whose origin is the world pose ``origin``."""
    c, s = math.cos(origin.yaw), math.sin(origin.yaw)
    dx, dy = p.x - origin.x, p.y - origin.y
    return Pose2(c * dx + s * dy, -s * dx + c * dy, wrap(p.yaw - origin.yaw))


class DriverSim:
    """The simulated ``robot`` served as the drivers of ``profile`` on ``graph``."""

    def __init__(
        self,
        graph: RosGraph,
        robot: Robot,
        rig: Rig,
        profile: DriverProfile,
        opts: DriverSimOptions,
        published: tuple[PinholeCamera, PinholeCamera] | None = None,
    ) -> None:
        """``published``: the cameras (1, 2) as the drivers publish them, when not the
        rendering robot's own (``full_resolution``: the unscaled rig's)."""
        opts.check()
        self.graph, self.robot, self.rig, self.profile, self.opts = graph, robot, rig, profile, opts
        # the simulator's cameras render at any pose (a simulated robot's, see make_sim_robot)
        self.cam1 = cast(_Renders1, robot.camera1)
        self.cam2 = cast(_Renders2, robot.camera2)
        self.time = SimTime(opts.rate)
        self.stop_event = threading.Event()
        self.lock = threading.RLock()
        self.group = ReentrantCallbackGroup()
        self.rng = np.random.default_rng(opts.seed)
        need = ("base", "pan_tilt", "camera1", "camera2")
        missing = [r for r in need if r not in profile.devices]
        if missing:
            raise ConfigError(
                f"{profile.path}: the driver simulator serves ROS 2 driver backends for "
                f"{', '.join(need)}; {', '.join(missing)} use another backend"
            )
        # robot state
        self.base = _Segment((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        self.gimbal = _Segment((0.0, 0.0), (0.0, 0.0), 0.0, 0.0)
        self.claimed = self.powered = self.standing = False
        self.goals = 0
        self.odom_origin = Pose2(0.0, 0.0, 0.0)  # where odometry's frame starts, in the world
        self._stop_walk = threading.Event()
        self._pending_triggers: list[float] = []
        self._render_cache: dict[tuple[Any, ...], Any] = {}  # the last render per camera
        self.faults: dict[str, Any] = {**FAULTS, **opts.faults}
        self.published = published or (robot.camera1.camera, robot.camera2.camera)
        #: what the drivers' parts publish: on every /clock tick, at state_hz, at stream_hz
        #: (each ``fn(t)`` with the simulated time)
        self.on_tick: list[Callable[[float], None]] = []
        self.on_state: list[Callable[[float], None]] = []
        self.on_stream: list[Callable[[float], None]] = []
        self._make_sim_node()
        for role, device in profile.devices.items():
            self._serve(role, device)

    def _serve(self, role: str, device: Any) -> None:
        """The driver of ``role``, served by its registry entry's simulator counterpart."""
        simulate = getattr(device.entry, "simulate", None)
        if simulate is None:
            raise ConfigError(
                f"{self.profile.path}: devices.{role}: the driver simulator has no "
                f"counterpart of backend '{device.backend}'"
            )
        simulate(self, device.config)

    # -- nodes -----------------------------------------------------------------------------------
    def _make_sim_node(self) -> None:
        self.sim = self.graph.create_node(SIM_NODE)
        for k, v in self.faults.items():
            self.sim.declare_parameter(f"fault.{k}", v)
        self.sim.add_on_set_parameters_callback(self._on_fault_params)
        self.sim.create_service(Trigger, "~/reset", self._reset, callback_group=self.group)
        self.pub_clock = self.sim.create_publisher(Clock, "/clock", 10)

    def serve_spot_ros2(self, cb: Any) -> None:
        """spot_ros2's services, ``trajectory`` action, odometry and legs' joint states."""
        g, grp = self.graph, self.group
        self.c_base = cb
        self.spot = g.create_node("spot_ros2", namespace="/" + cb.spot_name.strip("/"))
        self.pub_odom = self.spot.create_publisher(Odometry, cb.name("odometry"), _LATCHED)
        self.pub_legs = self.spot.create_publisher(
            JointState, join_name(cb.spot_name, "joint_states"), _LATCHED
        )
        for s, fn in (
            ("claim", self._claim),
            ("power_on", self._power_on),
            ("stand", self._stand),
            ("stop", self._stop),
        ):
            self.spot.create_service(Trigger, cb.name(s), fn, callback_group=grp)
        for s, fn in (("sit", self._sit), ("release", self._release)):
            self.spot.create_service(Trigger, join_name(cb.spot_name, s), fn, callback_group=grp)
        traj = build_interfaces.load_actions("spot_msgs").Trajectory
        self.Trajectory = traj
        self._traj_server = ActionServer(
            self.spot,
            traj,
            cb.name("trajectory"),
            execute_callback=self._execute_trajectory,
            goal_callback=self._spot_goal,
            cancel_callback=lambda _g: CancelResponse.REJECT,  # spot_ros2: use stop
            callback_group=grp,
        )
        self.on_state.append(self._publish_spot_state)

    def serve_flir_ptu(self, cg: Any) -> None:
        """flir_ptu_driver: node ptu_driver in the command's namespace, depth-1 topics."""
        self.c_gimbal = cg
        ns, _ = _node_path(cg.cmd)
        self.ptu = self.graph.create_node("ptu_driver", namespace=ns or "/")
        self.pub_joints = self.ptu.create_publisher(JointState, cg.joint_states, 1)
        self.ptu.create_subscription(
            JointState, cg.cmd, self._on_ptu_cmd, 1, callback_group=self.group
        )
        self.on_state.append(self._publish_gimbal_state)

    def serve_jtc(self, cg: Any) -> None:
        """ros2_control's joint_trajectory_controller and its ``/joint_states``."""
        self.c_gimbal = cg
        ns, name = _node_path(cg.action.rsplit("/", 1)[0] or "/gimbal_controller")
        self.jtc = self.graph.create_node(name, namespace=ns)
        self.pub_joints = self.jtc.create_publisher(JointState, cg.joint_states, 10)
        fjt = build_interfaces.load_actions("control_msgs").FollowJointTrajectory
        self.FJT = fjt
        self._jtc_server = ActionServer(
            self.jtc,
            fjt,
            cg.action,
            execute_callback=self._execute_jtc,
            goal_callback=self._jtc_goal,
            cancel_callback=lambda _g: CancelResponse.ACCEPT,
            callback_group=self.group,
        )
        self.on_state.append(self._publish_gimbal_state)

    def serve_zed(self, cz: Any) -> None:
        """The ZED wrapper's colour and depth streams, each with its camera_info."""
        self.c_zed = cz
        ns, name = _node_path(cz.node)
        self.zed = self.graph.create_node(name, namespace=ns)
        self.zed.declare_parameter(cz.openni_depth_mode_param, self.opts.openni_depth_mode)
        self.pub_zed = {
            w: self.zed.create_publisher(CameraInfo if "info" in w else Image, cz.topic(w), _SENSOR)
            for w in ("image", "camera_info", "depth", "depth_info")
        }
        self.on_stream.append(self._stream_zed)

    def serve_spinnaker(self, cf: Any) -> None:
        """spinnaker_camera_driver: its image, camera_info and trigger parameters."""
        self.c_flir = cf
        ns, name = _node_path(cf.node)
        self.flir = self.graph.create_node(name, namespace=ns)
        self.flir.declare_parameter(cf.trigger_mode_param, "Off")
        self.flir.declare_parameter(cf.trigger_source_param, "Line0")  # Spinnaker's power-up
        self.flir.declare_parameter("trigger_selector", "FrameStart")
        self.flir.declare_parameter(cf.exposure_auto_param, "Continuous")
        self.flir.declare_parameter(cf.exposure_param, 5000.0)
        self.flir.declare_parameter(cf.gain_auto_param, "Continuous")
        self.flir.declare_parameter(cf.gain_param, 0.0)
        self.flir.declare_parameter(
            cf.trigger_software_param,
            None,  # a command: no value, any type (spinnaker_camera_driver's "command" entries)
            ParameterDescriptor(dynamic_typing=True),
        )
        self.flir.add_on_set_parameters_callback(self._on_flir_params)
        self.pub_flir = {
            w: self.flir.create_publisher(
                CameraInfo if w == "camera_info" else Image, cf.topic(w), _SENSOR
            )
            for w in ("image", "camera_info")
        }
        self.on_stream.append(self._stream_flir)
        self.on_tick.append(self._fire_due)

    # -- life cycle ------------------------------------------------------------------------------
    def start(self) -> DriverSim:
        self.robot.connect()
        # the robot's own lights are on for the whole mission (the profile has none to switch)
        self.robot.lights.set_flood(True)
        self.robot.lights.set_inspection(True, 1.0)
        self._threads = [
            threading.Thread(target=self._loop_state, name="sim-state", daemon=True),
            threading.Thread(target=self._loop_streams, name="sim-streams", daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        self.stop_event.set()
        for t in getattr(self, "_threads", []):
            t.join(timeout=5.0)
        self.robot.disconnect()

    # -- faults ----------------------------------------------------------------------------------
    def _on_fault_params(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name.startswith("fault."):
                k = p.name[len("fault.") :]
                if k not in FAULTS:
                    return SetParametersResult(successful=False, reason=f"unknown fault {k}")
                self.faults[k] = p.value
        return SetParametersResult(successful=True)

    def _reset(self, _req: Any, resp: Any) -> Any:
        with self.lock:
            t = self.time.now()
            self.base = _Segment((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), t, t)
            self.odom_origin = Pose2(0.0, 0.0, 0.0)
            self.gimbal = _Segment((0.0, 0.0), (0.0, 0.0), t, t)
            self.claimed = self.powered = self.standing = False
            self._pending_triggers.clear()
            self.goals = 0
        resp.success, resp.message = True, "reset"
        return resp

    # -- state -----------------------------------------------------------------------------------
    def base_pose(self, t: float) -> Pose2:
        x, y, yaw = self.base.at(t)
        return Pose2(x, y, yaw)

    def _loop_state(self) -> None:
        o = self.opts
        next_state = 0.0
        while not self.stop_event.wait(1.0 / o.clock_hz):
            now = self.time.now()
            self.pub_clock.publish(Clock(clock=self.time.msg(now)))
            if time.monotonic() >= next_state:
                next_state = time.monotonic() + 1.0 / o.state_hz
                for fn in self.on_state:
                    fn(now)
            for fn in self.on_tick:
                fn(now)

    def _publish_gimbal_state(self, t: float) -> None:
        with self.lock:
            pan, tilt = self.gimbal.at(t)
        js = JointState()
        js.header.stamp = self.time.msg(t)
        js.name, js.position = list(self.c_gimbal.joints), [float(pan), float(tilt)]
        self.pub_joints.publish(js)

    def _publish_spot_state(self, t: float) -> None:
        cb = self.c_base
        with self.lock:
            world = self.base_pose(t)
            at = float(self.faults["odometry_reset_at_m"])
            if at > 0 and world.x >= at:
                self.faults["odometry_reset_at_m"] = 0.0  # a driver restarts once
                self.odom_origin = world
            p = _relative(world, self.odom_origin)  # in odometry's own frame
        stamp = self.time.msg(t)
        prefix = cb.spot_name.strip("/") + "/" if cb.spot_name.strip("/") else ""
        m = Odometry()
        m.header.stamp, m.header.frame_id = stamp, prefix + "odom"
        m.child_frame_id = prefix + "body"
        m.pose.pose.position.x, m.pose.pose.position.y = p.x, p.y
        m.pose.pose.orientation.z, m.pose.pose.orientation.w = (
            math.sin(p.yaw / 2),
            math.cos(p.yaw / 2),
        )
        self.pub_odom.publish(m)
        legs = JointState()
        legs.header.stamp = stamp
        legs.name, legs.position = [prefix + n for n in SPOT_LEGS], [0.0] * len(SPOT_LEGS)
        self.pub_legs.publish(legs)

    # -- cameras ---------------------------------------------------------------------------------
    def _render1(self, x: float) -> tuple[np.ndarray, np.ndarray]:
        key = ("c1", round(x, 4))
        if key not in self._render_cache:
            res, _ = self.cam1.render_at(x)
            self._render_cache = {k: v for k, v in self._render_cache.items() if k[0] != "c1"}
            self._render_cache[key] = (res.rgb, res.depth)
        return self._render_cache[key]

    def _render2(self, x: float, pan: float, tilt: float) -> np.ndarray:
        key = ("c2", round(x, 4), round(pan, 5), round(tilt, 5))
        if key not in self._render_cache:
            res, _ = self.cam2.render_at(pan, tilt, x)
            self._render_cache = {k: v for k, v in self._render_cache.items() if k[0] != "c2"}
            self._render_cache[key] = res.rgb
        return self._render_cache[key]

    def _loop_streams(self) -> None:
        period = 1.0 / self.opts.stream_hz
        while not self.stop_event.wait(period):
            for fn in self.on_stream:
                fn(self.time.now())

    def _stream_zed(self, t: float) -> None:
        if self.faults["camera1_streaming"]:
            self._publish_zed(t)

    def _stream_flir(self, t: float) -> None:
        if self.flir.get_parameter(self.c_flir.trigger_mode_param).value == "Off":
            self._publish_flir(t)

    def _publish_zed(self, t: float) -> None:
        cz = self.c_zed
        with self.lock:
            x = self.base_pose(t).x
        rgb, depth = self._render1(x)
        stamp, frame = self.time.msg(t), cz.frame_id
        cam = self.published[0]
        rgb, depth = enlarge(rgb, cam.width, cam.height), enlarge(depth, cam.width, cam.height)
        if self.zed.get_parameter(cz.openni_depth_mode_param).value:
            d = np.where(np.isfinite(depth), np.clip(np.round(depth * 1000), 0, 65535), 0)
            dmsg = _image(d.astype(np.uint16), "16UC1", stamp, frame)
        else:
            dmsg = _image(depth.astype(np.float32), "32FC1", stamp, frame)
        self.pub_zed["depth"].publish(dmsg)
        self.pub_zed["depth_info"].publish(_info(cam, stamp, frame))
        self.pub_zed["camera_info"].publish(_info(cam, stamp, frame))
        enc = self.opts.camera1_encoding
        self.pub_zed["image"].publish(_image(encode_colour(rgb, enc), enc, stamp, frame))

    def _publish_flir(self, t: float) -> None:
        with self.lock:
            x = self.base_pose(t).x
            pan, tilt = self.gimbal.at(t)
        cam = self.published[1]
        rgb = enlarge(self._render2(x, pan, tilt), cam.width, cam.height)
        stamp, frame = self.time.msg(t), self.c_flir.frame_id
        self.pub_flir["camera_info"].publish(_info(cam, stamp, frame))
        enc = self.opts.camera2_encoding
        self.pub_flir["image"].publish(_image(encode_colour(rgb, enc), enc, stamp, frame))

    def _fire_due(self, now: float) -> None:
        with self.lock:
            due = [t for t in self._pending_triggers if t <= now]
            self._pending_triggers = [t for t in self._pending_triggers if t > now]
        for t in due:
            self._publish_flir(t)

    def _on_flir_params(self, params: list[Parameter]) -> SetParametersResult:
        cf = self.c_flir
        mode = self.flir.get_parameter(cf.trigger_mode_param).value
        for p in params:
            if p.name in (cf.trigger_source_param, "trigger_selector") and mode != "Off":
                # Spinnaker: TriggerSource/TriggerSelector are writable only with TriggerMode Off
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} can only change while {cf.trigger_mode_param} is Off",
                )
            if p.name == cf.trigger_mode_param:
                mode = p.value
            if p.name == cf.trigger_software_param:
                src = self.flir.get_parameter(cf.trigger_source_param).value
                if mode == "On" and src == "Software" and self.faults["camera2_triggered_frames"]:
                    with self.lock:
                        if int(self.faults["camera2_lose_fired"]) > 0:
                            self.faults["camera2_lose_fired"] -= 1
                            continue
                        self._pending_triggers.append(self.time.now() + self.opts.trigger_delay_s)
        return SetParametersResult(successful=True)

    # -- spot_ros2 -------------------------------------------------------------------------------
    def _trigger(self, resp: Any, ok: bool, message: str) -> Any:
        resp.success, resp.message = ok, message
        return resp

    def _claim(self, _r: Any, resp: Any) -> Any:
        self.claimed = True
        if not int(self.faults["spot_lease_lost_at_goal"]):
            self.faults["spot_lease_lost"] = False  # the lease is ours again
        return self._trigger(resp, True, "Success")

    def _release(self, _r: Any, resp: Any) -> Any:
        self.claimed = self.powered = self.standing = False
        return self._trigger(resp, True, "Success")

    def _power_on(self, _r: Any, resp: Any) -> Any:
        if not self.claimed:
            return self._trigger(resp, False, "Robot is not claimed")
        self.powered = True
        return self._trigger(resp, True, "Success")

    def _stand(self, _r: Any, resp: Any) -> Any:
        if not (self.claimed and self.powered):
            return self._trigger(resp, False, "Robot is not claimed or powered on")
        self.standing = True
        return self._trigger(resp, True, "Success")

    def _sit(self, _r: Any, resp: Any) -> Any:
        self.standing = False
        return self._trigger(resp, True, "Success")

    def _stop(self, _r: Any, resp: Any) -> Any:
        self._halt()
        return self._trigger(resp, True, "Success")

    def _halt(self) -> None:
        with self.lock:
            t = self.time.now()
            p = self.base.at(t)
            self.base = _Segment(p, p, t, t)
        self._stop_walk.set()

    def _spot_goal(self, _goal: Any) -> GoalResponse:
        self.goals += 1
        f = self.faults
        n = int(f["die_at_goal"])
        if n and self.goals >= n:
            self.spot.get_logger().error(f"simulated driver death at trajectory goal {self.goals}")
            os._exit(17)
        if 0 < int(f["camera1_stop_at_goal"]) <= self.goals:
            f["camera1_streaming"] = False
        if 0 < int(f["spot_lease_lost_at_goal"]) <= self.goals:
            f["spot_lease_lost"] = True
        return GoalResponse.ACCEPT  # spot_ros2 accepts every goal

    def _execute_trajectory(self, gh: Any) -> Any:
        req, res = gh.request, self.Trajectory.Result()
        if req.target_pose.header.frame_id != "body":
            gh.abort()
            res.success, res.message = False, "frame_id of target_pose must be 'body'"
            return res
        if req.duration.sec <= 0:
            gh.abort()
            res.success, res.message = False, "duration must be larger than 0"
            return res
        duration = float(req.duration.sec)  # the driver reads whole seconds only
        t0 = self.time.now()
        able = (
            self.claimed and self.powered and self.standing and not self.faults["spot_lease_lost"]
        )
        fb = self.Trajectory.Feedback()
        if able:
            self._stop_walk.clear()
            self._start_walk(req, t0, duration)
        while self.time.now() - t0 <= duration:
            with self.lock:
                arrived = self.time.now() >= self.base.t1
            if able and (arrived or self._stop_walk.is_set()):
                break
            fb.feedback = "Moving to goal"
            gh.publish_feedback(fb)
            time.sleep(0.05)
        with self.lock:
            done = able and self.time.now() >= self.base.t1 and not self._stop_walk.is_set()
        if done:
            gh.succeed()
            res.success, res.message = True, ""
        elif able and self._stop_walk.is_set():
            gh.abort()
            res.success, res.message = False, "not at goal"
        else:
            self._halt()
            gh.abort()
            res.success, res.message = False, "timeout"
        return res

    def _start_walk(self, req: Any, t0: float, duration: float) -> None:
        """Walk from the current pose to the body-frame goal at the rig's speed (stopping where
        the duration runs out if it is too short)."""
        rig_speed = self._base_speed()
        q = req.target_pose.pose
        bx, by, byaw = float(q.position.x), float(q.position.y), yaw_of(q.orientation)
        with self.lock:
            cur = self.base_pose(t0)
            c, s = math.cos(cur.yaw), math.sin(cur.yaw)
            dist = math.hypot(bx, by)
            drift = float(self.faults["lateral_drift_per_m"]) * dist
            err = self.rng.standard_normal(2) * self.opts.stop_error_m
            gx = cur.x + c * bx - s * by - s * drift + err[0]
            gy = cur.y + s * bx + c * by + c * drift + err[1]
            gyaw = wrap(cur.yaw + byaw)
            t_walk = max(dist / rig_speed, abs(byaw) / 0.6, 0.5)
            if t_walk > duration:  # it stops where the time runs out
                f = duration / t_walk
                gx, gy = cur.x + f * (gx - cur.x), cur.y + f * (gy - cur.y)
                gyaw = wrap(cur.yaw + f * byaw)
                t_walk = duration + 1.0  # never "arrives": the goal times out
            self.base = _Segment((cur.x, cur.y, cur.yaw), (gx, gy, gyaw), t0, t0 + t_walk)

    def _base_speed(self) -> float:
        return self.rig.base_speed_m_s

    # -- joint_trajectory_controller ---------------------------------------------------------------
    def _limits(self) -> tuple[tuple[float, float], tuple[float, float]]:
        s = float(self.faults["gimbal_limit_scale"])
        (a, b), (c, d) = self.robot.pan_tilt.limits_rad
        return (a * s, b * s), (c * s, d * s)

    def _jtc_goal(self, goal: Any) -> GoalResponse:
        tr = goal.trajectory
        joints = set(self.c_gimbal.joints)
        valid = (
            set(tr.joint_names) == joints
            and len(tr.joint_names) == len(joints)
            and len(tr.points) > 0
            and all(len(p.positions) == len(joints) for p in tr.points)
        )
        times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in tr.points]
        valid = valid and all(b > a for a, b in itertools.pairwise(times))
        last = tr.points[-1] if tr.points else None
        if last is not None and last.velocities and any(v != 0 for v in last.velocities):
            valid = False
        if not valid or self.faults["gimbal_reject_goals"]:
            return GoalResponse.REJECT  # at goal response, with no error code
        return GoalResponse.ACCEPT

    def _execute_jtc(self, gh: Any) -> Any:
        req, res = gh.request, self.FJT.Result()
        tr = req.trajectory
        pos = dict(zip(tr.joint_names, tr.points[-1].positions, strict=True))
        pan_j, tilt_j = self.c_gimbal.joints
        target = (float(pos[pan_j]), float(pos[tilt_j]))
        (plo, phi), (tlo, thi) = self._limits()
        reached = (min(max(target[0], plo), phi), min(max(target[1], tlo), thi))  # URDF clamp
        tfs = tr.points[-1].time_from_start
        t_traj = tfs.sec + tfs.nanosec * 1e-9
        t0 = self.time.now()
        with self.lock:
            cur = self.gimbal.at(t0)
            swing = max(abs(reached[0] - cur[0]), abs(reached[1] - cur[1]))
            t1 = t0 + max(t_traj, swing / self._slew())
            self.gimbal = _Segment(cur, reached, t0, t1)
        self.time.wait_until(t1, self.stop_event)
        tol = {t.name: t.position for t in req.goal_tolerance if t.position > 0}
        default = self.opts.jtc_goal_tolerance_rad
        errs = {pan_j: abs(reached[0] - target[0]), tilt_j: abs(reached[1] - target[1])}
        for j, e in errs.items():
            lim = tol.get(j, default)
            if lim > 0 and e > lim:
                gh.abort()
                res.error_code = self.FJT.Result.GOAL_TOLERANCE_VIOLATED
                res.error_string = (
                    f"Aborted due to goal tolerance violation: joint {j} position error "
                    f"{e:.4f} > {lim:.4f}"
                )
                return res
        gh.succeed()
        res.error_code = self.FJT.Result.SUCCESSFUL
        return res

    def _slew(self) -> float:
        return self.rig.slew_rad_s

    # -- FLIR PTU ------------------------------------------------------------------------------
    def _on_ptu_cmd(self, msg: JointState) -> None:
        """flir_ptu_driver's cmdCallback: position [pan, tilt] by order (two or ignored),
        velocity [pan, tilt] rad/s (else its default); the unit moves there at that speed
        and stops at its limits (``limits_enabled``)."""
        if len(msg.position) != 2:
            return  # the driver logs "wrong number of position elements" and does nothing
        speed = float(max(msg.velocity)) if len(msg.velocity) == 2 else self._slew()
        speed = speed if speed > 0 else self._slew()
        (plo, phi), (tlo, thi) = self._limits()
        target = (
            min(max(float(msg.position[0]), plo), phi),
            min(max(float(msg.position[1]), tlo), thi),
        )
        t0 = self.time.now()
        with self.lock:
            cur = self.gimbal.at(t0)
            swing = max(abs(target[0] - cur[0]), abs(target[1] - cur[1]))
            self.gimbal = _Segment(cur, target, t0, t0 + swing / speed)


def serve_driver_sim(
    profile: DriverProfile,
    opts: Any,
    sim_opts: DriverSimOptions,
    *,
    domain_id: int | None = None,
    stop: threading.Event | None = None,
    ready: threading.Event | None = None,
) -> None:
    """Serve the simulated robot of launch options ``opts`` (scene, rig, camera scale, seed)
    as the drivers of ``profile`` until ``stop`` is set."""
    from culvert_vision.app import launch
    from culvert_vision.app.profile import load_robot_profile

    if not opts.robot.scene:
        raise ConfigError("the driver simulator serves a simulated robot: give a scene (--scene)")
    # the simulated robot, built as inspect --sim builds it (the shipped sim profile)
    rig = launch.load_rig_for(opts)
    scene, _ = launch.load_scene_for(opts)
    robot, _ = launch.build_devices(opts, load_robot_profile("sim"), rig, scene)
    published = None
    if sim_opts.full_resolution:
        from culvert_vision.config.rig import load_rig

        full = load_rig(opts.robot.rig)
        published = (full.camera1, full.camera2)
    stop = stop or threading.Event()
    with RosGraph(domain_id, num_threads=8) as graph:
        sim = DriverSim(graph, robot, rig, profile, sim_opts, published).start()
        if ready is not None:
            ready.set()
        try:
            stop.wait()
        finally:
            sim.close()
