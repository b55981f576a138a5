"""One device registry: a new ROS 2 driver registered in one place (one ``DeviceBackend``
entry: its options type, its client's factory, its simulator counterpart) is loadable from a
robot profile (typed, checked options), buildable by the app and served by the driver
simulator, with nothing else to edit; and its client reads the robot's pose from the base the
factory hands it, not from a shared context."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from culvert_vision.app.devices import DEVICE_BACKENDS, BuildContext, device_backend
from culvert_vision.app.profile import load_robot_profile
from culvert_vision.app.registry import registry
from culvert_vision.errors import ConfigError
from culvert_vision.ros2.drivers.backends import driver_backend, driver_context
from culvert_vision.ros2.drivers.profile import driver_profile, load_driver_profile


@dataclass(frozen=True)
class BeaconConfig:
    """A made-up camera-1 driver: it publishes ``std_msgs/String`` frames on ``topic``."""

    topic: str = "/beacon/frames"
    label: str = "beacon"


class BeaconCamera:
    """The client: counts the driver's frames; where the robot is comes from its base."""

    name = "camera1"

    def __init__(self, node: Any, cfg: BeaconConfig, pose_x: Any) -> None:
        self.node, self.cfg, self.pose_x = node, cfg, pose_x
        self.frames: list[str] = []
        self._sub: Any = None

    def connect(self) -> None:
        from std_msgs.msg import String

        self._sub = self.node.create_subscription(
            String, self.cfg.topic, lambda m: self.frames.append(m.data), 10
        )

    def disconnect(self) -> None:
        if self._sub is not None:
            self.node.destroy_subscription(self._sub)
            self._sub = None


def _beacon(cfg: BeaconConfig, ctx: Any) -> BeaconCamera:
    return BeaconCamera(driver_context(ctx).node, cfg, ctx.device("base").pose_x)


def _sim_beacon(sim: Any, cfg: BeaconConfig) -> None:
    from std_msgs.msg import String

    pub = sim.graph.create_node("beacon_driver").create_publisher(String, cfg.topic, 10)
    sim.on_stream.append(lambda t: pub.publish(String(data=f"{cfg.label} at {t:.2f}")))


#: The one place the new driver is registered.
BACKENDS = registry(
    *DEVICE_BACKENDS.values(),
    driver_backend("camera1", "beacon", _beacon, BeaconConfig, _sim_beacon),
)


def _profile(tmp: Path, **camera1: Any) -> Path:
    d = yaml.safe_load(load_driver_profile("spot-ros2-zed-flir").source)
    d["devices"]["camera1"] = {"backend": "beacon", **camera1}
    path = tmp / "beacon.yaml"
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def test_a_registered_driver_loads_from_a_profile_with_typed_checked_options(
    tmp_path: Path,
) -> None:
    profile = load_robot_profile(_profile(tmp_path, label="culvert 7"))
    drivers = driver_profile(profile, BACKENDS)
    assert drivers is not None
    assert drivers.config("camera1") == BeaconConfig(label="culvert 7")
    assert drivers.devices["camera1"].entry.simulate is _sim_beacon
    assert set(drivers.devices) == {"base", "pan_tilt", "camera1", "camera2"}

    typo = load_robot_profile(_profile(tmp_path, lable="x"))
    with pytest.raises(ConfigError, match=r"devices\.camera1: unknown option\(s\) \['lable'\]"):
        driver_profile(typo, BACKENDS)
    # unregistered, the app names the backend and what is registered
    ctx = BuildContext(rig=_rig(), profile=profile)
    with pytest.raises(ConfigError, match=r"no 'beacon' backend for the camera1.*zed-ros2"):
        device_backend("camera1", "beacon", ctx)
    assert device_backend("camera1", "beacon", BuildContext(rig=ctx.rig, backends=BACKENDS))


def _rig() -> Any:
    from culvert_vision.app.launch import scaled_rig
    from culvert_vision.config.rig import load_rig

    return scaled_rig(load_rig(None), 0.1)


def test_a_registered_driver_is_built_by_the_app_and_served_by_the_simulator(
    graph: Any, tmp_path: Path
) -> None:
    from rclpy.parameter import Parameter

    from culvert_vision.app import launch
    from culvert_vision.ros2.driver_sim import DriverSim, DriverSimOptions
    from culvert_vision.ros2.drivers import make_driver_robot

    rig, profile = _rig(), load_robot_profile(_profile(tmp_path, label="culvert 7"))
    drivers = driver_profile(profile, BACKENDS)
    assert drivers is not None
    opts = launch.LaunchOptions.of(sim="smoke", camera_scale=0.1)
    sim_robot, _ = launch.build_devices(
        opts, load_robot_profile("sim"), rig, launch.load_scene_for(opts)[0]
    )
    sim = DriverSim(graph, sim_robot, rig, drivers, DriverSimOptions(rate=10.0, stream_hz=20.0))
    sim.start()
    node = graph.create_node(
        "beacon_client", parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    robot = make_driver_robot(node, rig, profile, sim_time=True, backends=BACKENDS)
    cam = robot.camera1
    try:
        assert isinstance(cam, BeaconCamera) and cam.cfg.label == "culvert 7"
        assert cam.pose_x == robot.base.pose_x  # the base its factory handed it
        cam.connect()
        deadline = time.monotonic() + 30.0
        while not cam.frames and time.monotonic() < deadline:
            time.sleep(0.05)
        assert cam.frames and cam.frames[-1].startswith("culvert 7 at ")
    finally:
        cam.disconnect()
        sim.close()


def test_the_missions_driver_robot_walks_behind_the_motion_guard(
    graph: Any, tmp_path: Path
) -> None:
    """The vendor's driver walks wherever it is told: the mission's robot over the drivers
    has the culvert bounds, the step limit and the slip check of its profile in front of it."""
    from culvert_vision.robots.guard import GuardedBase
    from culvert_vision.ros2.names import RosNames
    from culvert_vision.ros2.sim_mission import _RobotLink

    d = yaml.safe_load(load_driver_profile("spot-ros2-zed-flir").source)
    d["safety"] |= {"max_step_m": 2.5, "max_slip_m": 0.2}
    path = tmp_path / "guarded.yaml"
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    profile = load_robot_profile(path)
    link = _RobotLink(
        graph, graph.create_node("guard_client"), RosNames(), driver_profile(profile), False,
        tmp_path, serve_sim=False,
    )  # fmt: skip
    ctx = BuildContext(rig=_rig(), profile=profile, run_dir=tmp_path, length_m=12.0)
    robot = link.make_robot(ctx)
    try:
        assert isinstance(robot.base, GuardedBase)
        assert (robot.base.config.length_m, robot.base.config.max_step_m) == (12.0, 2.5)
        assert robot.base.config.max_slip_m == 0.2
    finally:
        ctx.close()
