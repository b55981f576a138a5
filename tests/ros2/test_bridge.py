"""The simulator bridge and the ROS-backed devices, over a real graph (Fast DDS, loopback)."""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np
import pytest
from ros2_fake_robot import fake_robot, small_rig

from culvert_vision.mission.hardware import HardwareFault


def test_image_and_action_round_trip(graph: Any) -> None:
    """A pub/sub of an image and a MoveAxial goal-feedback-result cycle, across two nodes."""
    import threading

    from rclpy.action import ActionClient, ActionServer
    from sensor_msgs.msg import Image

    from culvert_vision.ros2 import build_interfaces
    from culvert_vision.ros2.convert import image_array, image_msg, to_time
    from culvert_vision.ros2.graph import wait_future
    from culvert_vision.ros2.qos import latched

    a, b = graph.create_node("rt_a"), graph.create_node("rt_b")
    got: list[Image] = []
    ev = threading.Event()
    b.create_subscription(Image, "rt/image", lambda m: (got.append(m), ev.set()), latched())
    pub = a.create_publisher(Image, "rt/image", latched())
    depth = np.random.default_rng(1).uniform(0, 5, (7, 9)).astype(np.float32)
    depth[2, 3] = np.nan
    pub.publish(image_msg(depth, "32FC1", to_time(1.5), "cam"))
    assert ev.wait(10), "the image never arrived"
    back = image_array(got[0])
    assert back.dtype == np.float32 and back.shape == (7, 9)
    np.testing.assert_array_equal(back, depth)  # NaN-aware, bit-exact

    MoveAxial = build_interfaces.load_actions().MoveAxial

    def execute(gh: Any) -> Any:
        gh.publish_feedback(MoveAxial.Feedback(x_m=gh.request.x_m / 2))
        gh.succeed()
        return MoveAxial.Result(success=True, x_m=gh.request.x_m, duration_s=4.0)

    ActionServer(a, MoveAxial, "rt/move", execute)
    client = ActionClient(b, MoveAxial, "rt/move")
    assert client.wait_for_server(timeout_sec=10)
    feedback: list[float] = []
    gh = wait_future(
        client.send_goal_async(
            MoveAxial.Goal(x_m=3.0), feedback_callback=lambda f: feedback.append(f.feedback.x_m)
        ),
        10,
        "accept",
    )
    res = wait_future(gh.get_result_async(), 10, "result").result
    assert res.success and res.x_m == 3.0 and res.duration_s == 4.0
    deadline = time.monotonic() + 2
    while not feedback and time.monotonic() < deadline:
        time.sleep(0.01)
    assert feedback == [1.5]


@pytest.fixture
def bridged(graph: Any) -> Any:
    """A fake robot behind the bridge, and a ROS robot talking to it."""
    from culvert_vision.ros2.bridge import BRIDGE_NODE, SimBridge
    from culvert_vision.ros2.devices import RosRobotConfig, make_ros_robot

    rig = small_rig()
    sim = fake_robot(rig)
    bridge = SimBridge(graph.create_node(BRIDGE_NODE), sim).start()
    ros = make_ros_robot(
        graph.create_node("inspection_test"), rig, RosRobotConfig(expect_truth=True, timeout_s=10)
    )
    ros.connect()
    yield rig, sim, ros, bridge
    ros.disconnect()
    bridge.close()


def test_devices_over_the_bridge_match_the_robot(bridged: Any) -> None:
    rig, sim, ros, _bridge = bridged
    assert ros.clock.now() == 0.0

    r = ros.base.move_to(1.5)
    assert r.x_m == sim.base.pose_x() == pytest.approx(1.5001)  # where it really stopped
    assert r.duration_s == pytest.approx(1.5 / rig.base_speed_m_s)
    assert ros.base.pose_x() == sim.base.pose_x()
    assert ros.clock.now() == pytest.approx(sim.clock.now(), abs=1e-9)

    cmd = ros.pan_tilt.command(math.radians(80), math.radians(10))  # past the pan limit
    assert cmd.clamped and cmd.pan_rad == rig.pan_limits_rad[1]
    assert ros.pan_tilt.read() == sim.pan_tilt.read() == (cmd.pan_rad, cmd.tilt_rad)
    assert cmd.duration_s == pytest.approx(cmd.pan_rad / rig.slew_rad_s, abs=1e-6)

    f = ros.camera1.capture()
    g = sim.camera1.capture()  # the same pose renders the same frame
    np.testing.assert_array_equal(f.rgb, g.rgb)
    np.testing.assert_array_equal(f.depth, g.depth)
    assert f.camera == rig.camera1 and f.x_m == g.x_m
    np.testing.assert_array_equal(f.T_S_C1, g.T_S_C1)
    assert f.truth is not None and f.truth["defect_ids"] == ["D1"]
    np.testing.assert_array_equal(f.truth["defect_mask"], g.truth["defect_mask"])
    assert f.truth["defect_mask"].dtype == np.int16

    c2 = ros.camera2.capture()
    assert c2.rgb.shape == (rig.camera2.height, rig.camera2.width, 3)
    assert (c2.pan_rad, c2.tilt_rad, c2.x_m) == (cmd.pan_rad, cmd.tilt_rad, sim.base.pose_x())
    np.testing.assert_array_equal(c2.T_S_C2, rig.T_S_C2(c2.pan_rad, c2.tilt_rad, c2.x_m))

    back = ros.base.move_to(-1e-4)  # stops long, exactly at x = 0: a falsy pose is a pose
    assert back.x_m == 0.0 == ros.base.pose_x()

    t0 = sim.clock.now()
    ros.clock.sleep(5.0)
    assert sim.clock.now() == t0 + 5.0
    assert ros.clock.now() == pytest.approx(sim.clock.now(), abs=1e-9)

    ros.lights.set_flood(True)
    ros.lights.set_inspection(True, 0.4)
    ros.lights.set_inspection(False)
    assert sim.lights.log == [
        ("flood", True),
        ("inspection", True, 0.4),
        ("inspection", False, 0.4),
    ]


def test_a_robot_fault_reaches_the_caller_as_a_hardware_fault(bridged: Any) -> None:
    _rig, sim, ros, bridge = bridged
    sim.base.fail_beyond_m = 2.0
    with pytest.raises(HardwareFault, match="e-stop") as err:
        ros.base.move_to(3.0)
    assert err.value.device == "base"
    assert any("e-stop" in f for f in bridge.faults)
    ros.safe_state()  # stop + lights off over the graph, never raises
    assert ("stop",) in sim.base.log

    def broken() -> None:
        raise RuntimeError("renderer bug")

    sim.camera1.capture = broken  # a bug in the robot adapter, not an e-stop
    t0 = time.monotonic()
    with pytest.raises(HardwareFault, match="robot adapter error: RuntimeError: renderer bug"):
        ros.camera1.capture()
    assert time.monotonic() - t0 < 5  # answered, not timed out


def test_visit_viewpoint_action_takes_an_operators_closeup(
    bridged: Any, graph: Any, tmp_path: Any
) -> None:
    """VisitViewpoint over the graph: move, aim (clamped), light, settle, capture, saved."""
    from types import SimpleNamespace

    from rclpy.action import ActionClient

    from culvert_vision.ros2.graph import wait_future
    from culvert_vision.ros2.inspection import InspectionNode

    rig, sim, ros, _bridge = bridged
    runner = SimpleNamespace(robot=ros, rig=rig, run_dir=tmp_path)
    node = InspectionNode(graph.create_node("inspection_visit"), runner)
    client = ActionClient(graph.create_node("operator"), node.Visit, node.n.visit_viewpoint)
    assert client.wait_for_server(timeout_sec=10)
    time.sleep(0.5)
    steps: list[str] = []
    goal = node.Visit.Goal(roi_id="W00-R1", x_m=2.0, pan_rad=0.3, tilt_rad=-1.0)  # tilt too far
    gh = wait_future(
        client.send_goal_async(goal, feedback_callback=lambda f: steps.append(f.feedback.step)),
        10,
        "accept",
    )
    assert gh.accepted
    res = wait_future(gh.get_result_async(), 20, "result").result
    assert res.success, res.message
    assert res.clamped and res.tilt_rad == rig.tilt_limits_rad[0] and res.pan_rad == 0.3
    assert res.x_m == sim.base.pose_x()
    assert (tmp_path / res.closeup_path).is_file()
    meta = json.loads((tmp_path / res.closeup_path).with_suffix(".json").read_text())
    assert meta["roi_id"] == "W00-R1" and meta["x_m"] == res.x_m
    assert [e for e in sim.lights.log if e[0] == "inspection"] == [
        ("inspection", True, 1.0),
        ("inspection", False, 1.0),
    ]
    deadline = time.monotonic() + 2
    while len(steps) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert steps == ["move", "aim", "light", "settle", "capture"]


def test_inspection_parameters_show_the_mission_of_the_launch_options(graph: Any) -> None:
    """rig, proposer, planner, ... are ROS parameters of the inspection node, declared from
    the launch options the mission is built from (as is: nothing is read back)."""
    from culvert_vision.app.launch import LaunchOptions
    from culvert_vision.ros2.inspection import InspectionParams
    from culvert_vision.ros2.sim_mission import params_of

    opts = LaunchOptions.of(sim="smoke", vlm="sim-oracle", seed=9, camera_scale=0.5)
    given = params_of(opts, "my-planner.yaml")
    node = graph.create_node("inspection_params", parameter_overrides=given.overrides())
    got = InspectionParams().declare(node)
    assert got == given
    assert (got.proposer, got.seed, got.scene, got.camera_scale) == ("sim-oracle", 9, "smoke", 0.5)
    assert got.waypoint_spacing_m == 5.0 and got.length_m == 0.0  # resolved; 0: the scene's
    assert node.get_parameter("planner").value == "my-planner.yaml"


def test_wait_discovered_finds_a_server_that_comes_late_and_times_out_on_none(graph: Any) -> None:
    """A service client waits for its server (one created while it waits is found), and one
    with no server gives up at its timeout."""
    import threading

    from std_srvs.srv import Trigger

    from culvert_vision.ros2.graph import wait_discovered

    a, b = graph.create_node("wd_a"), graph.create_node("wd_b")
    none = b.create_client(Trigger, "wd/nobody")
    t0 = time.monotonic()
    assert not wait_discovered(none, 0.3)
    assert 0.3 <= time.monotonic() - t0 < 5.0
    late = b.create_client(Trigger, "wd/late")
    timer = threading.Timer(0.2, lambda: a.create_service(Trigger, "wd/late", lambda _q, r: r))
    timer.start()
    try:
        assert wait_discovered(late, 20.0)
    finally:
        timer.cancel()
