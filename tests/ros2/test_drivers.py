"""Missions over the vendors' driver interfaces: the driver-shaped simulator
(``culvert-vision ros2 bridge --profile spot-ros2-zed-flir``) in another process on a private
domain, the mission in this one with the profile, and faults injected over the graph. Each
fault ends in the safe state with the fault journaled, and the run resumes to completion.

One simulator process serves the module (reset between tests, faults set as its parameters);
a driver that dies and a renamed profile need processes of their own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

RATE = 40.0  # simulated seconds per wall second
SCALE = "0.25"  # both cameras at a quarter of their resolution
LENGTH_M = 10.0
# private domains for this module's simulators (the session's other tests use 100..199)
DOMAIN = 200 + os.getpid() % 11
DOMAIN_2 = DOMAIN + 11  # a driver stack that dies
DOMAIN_3 = DOMAIN + 22  # the renamed profile's


def _profile_data() -> dict[str, Any]:
    from culvert_vision.ros2.drivers.profile import load_driver_profile

    data: dict[str, Any] = yaml.safe_load(load_driver_profile("spot-ros2-zed-flir").source)
    return data


def _write_profile(path: Path, data: dict[str, Any], **device_overrides: dict[str, Any]) -> Path:
    """A copy of the shipped profile with shorter timeouts for tests (a fault shows in seconds)
    and the given device options changed."""
    d = json.loads(json.dumps(data))
    dev = d["devices"]
    # short enough to keep the fault tests quick, long enough for a loaded 2-core machine
    dev["camera1"] |= {"stale_after_s": 2.5, "pair_timeout_s": 4.0}
    dev["camera2"] |= {"trigger_timeout_s": 3.0}
    # at 40x a wall second of a starved simulator is 40 s of its clock
    dev["base"] |= {"stale_after_s": 2.5, "max_clock_skew_s": 600.0}
    for role, opts in device_overrides.items():
        dev[role] |= opts
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


class Bridge:
    """``culvert-vision ros2 bridge --profile`` in its own process."""

    def __init__(self, profile: Path, domain: int, log: Path, *faults: str) -> None:
        cmd = [sys.executable, "-m", "culvert_vision.cli.main", "ros2", "bridge"]
        cmd += ["--profile", str(profile), "--scene", "smoke", "--camera-scale", SCALE]
        cmd += ["--rate", str(RATE), "--domain-id", str(domain)]
        for f in faults:
            cmd += ["--fault", f]
        self.log = log
        self.proc = subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


@dataclass
class Sim:
    """The module's simulator and a client to reset it and set its faults."""

    bridge: Bridge
    profile: Path
    set_params: Callable[..., None]
    reset: Callable[[], None]


@pytest.fixture(scope="module")
def sim(interfaces: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sim]:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from culvert_vision.ros2.driver_sim import SIM_NODE
    from culvert_vision.ros2.graph import RosGraph, wait_future

    tmp = tmp_path_factory.mktemp("drivers")
    profile = _write_profile(tmp / "profile.yaml", _profile_data())
    bridge = Bridge(profile, DOMAIN, tmp / "bridge.log")
    graph = RosGraph(DOMAIN).start()
    node = graph.create_node("test_sim_control")
    params = node.create_client(SetParameters, f"/{SIM_NODE}/set_parameters")
    reset_cli = node.create_client(Trigger, f"/{SIM_NODE}/reset")
    try:
        assert params.wait_for_service(timeout_sec=60), bridge.log.read_text()
        assert reset_cli.wait_for_service(timeout_sec=10)
        time.sleep(0.5)

        def set_params(**faults: Any) -> None:
            req = SetParameters.Request()
            req.parameters = [
                Parameter(f"fault.{k}", value=v).to_parameter_msg() for k, v in faults.items()
            ]
            resp = wait_future(params.call_async(req), 10, "set faults")
            assert all(r.successful for r in resp.results)

        def reset() -> None:
            set_params(
                camera1_streaming=True,
                camera2_triggered_frames=True,
                camera2_lose_fired=0,
                gimbal_reject_goals=False,
                spot_lease_lost=False,
                camera1_stop_at_goal=0,
                spot_lease_lost_at_goal=0,
                odometry_reset_at_m=0.0,
            )
            assert wait_future(reset_cli.call_async(Trigger.Request()), 10, "reset").success

        yield Sim(bridge, profile, set_params, reset)
    finally:
        graph.close()
        bridge.stop()


def _opts(profile: Path) -> Any:
    from culvert_vision.app.launch import LaunchOptions

    # 5 m spacing (two waypoints), not the offline proposer's 2.5 m: this is about the drivers
    return LaunchOptions.of(
        sim=None,
        vlm="offline",
        seed=0,
        length_m=LENGTH_M,
        robot=str(profile),
        waypoint_spacing_m=5.0,
    )


def _run(
    profile: Path,
    out: Path,
    domain: int,
    *,
    resume: Path | None = None,
    hook: Callable[[int, str], None] | None = None,
    record: bool = False,
) -> Any:
    """A mission with the profile (or a resume of one), as ``ros2 inspect --profile`` runs it;
    ``hook(waypoint, step)`` is called on every feedback (to inject a fault mid-mission)."""
    from culvert_vision.ros2.sim_mission import run_sim_mission

    def cancel(k: int, step: str, _p: float) -> bool:
        if hook is not None:
            hook(k, step)
        return False

    return run_sim_mission(
        _opts(profile),
        out,
        domain_id=domain,
        resume=resume,
        resume_robot=str(profile) if resume is not None else None,
        run_dir=None if resume is not None else out / "run",
        cancel=cancel,
        timeout_s=120.0,
        record=record,
    )


def _journal(run_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run_dir / "journal.jsonl").open()]


def _assert_faulted_safely(run_dir: Path, device: str, *words: str) -> str:
    """The run ended with the fault journaled, the safe state after it, findings marked
    interrupted; returns the fault's message."""
    j = _journal(run_dir)
    faults = [e for e in j if e["type"] == "fault"]
    assert faults, [e["type"] for e in j]
    msg = str(faults[0]["event"]["message"])
    assert faults[0]["event"]["device"] == device, msg
    for w in words:
        assert w in msg, msg
    i = j.index(faults[0])
    assert any(e["type"] == "safe_state" for e in j[i:]), "no safe state after the fault"
    doc = json.loads((run_dir / "findings.json").read_text())
    assert doc["summary"]["status"] == "interrupted"
    return msg


def _assert_completed(res: Any) -> dict[str, Any]:
    assert res.status == "completed", [(o.status, o.message) for o in res.outcomes]
    doc: dict[str, Any] = json.loads((res.run_dir / "findings.json").read_text())
    assert doc["findings"], "the mission found nothing"
    return doc


def _resume_completes(sim: Sim, run_dir: Path, profile: Path | None = None) -> dict[str, Any]:
    # the robot stays where the fault left it (the resume walks it back if needed)
    res = _run(profile or sim.profile, run_dir.parent, DOMAIN, resume=run_dir)
    doc = _assert_completed(res)
    assert any(e["type"] == "resume" for e in _journal(run_dir))
    return doc


# -- a whole mission --------------------------------------------------------------------------


def _assert_recording(path: Path) -> None:
    """``--record`` left an MCAP whose camera topics hold images that decode (ros2msg/CDR)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: dict[str, int] = {}
    shapes: dict[str, tuple[int, int, str]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _msg, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.name == "sensor_msgs/msg/Image":
                assert len(decoded.data) == decoded.step * decoded.height
                shapes[channel.topic] = (decoded.width, decoded.height, decoded.encoding)
    for topic in ("/zed/zed_node/rgb/color/rect/image", "/zed/zed_node/depth/depth_registered"):
        assert counts.get(topic, 0) >= 2, counts
    assert counts.get("/flir_camera/image_raw", 0) >= 1, counts  # the triggered close-ups
    assert counts.get("/inspection/events", 0) >= 1, counts
    assert shapes["/zed/zed_node/rgb/color/rect/image"][2] == "bgra8"


def test_mission_over_the_vendor_drivers_completes(sim: Sim, tmp_path: Path) -> None:
    sim.reset()
    t0 = time.monotonic()
    res = _run(sim.profile, tmp_path, DOMAIN, record=True)
    wall = time.monotonic() - t0
    doc = _assert_completed(res)
    run = res.run_dir
    _assert_recording(run / "recording.mcap")
    assert [o.status for o in res.outcomes] == ["succeeded", "succeeded"]
    # the profile is kept in the run folder, with the topics the mission used
    assert (run / "robot-profile.yaml").read_text() == sim.profile.read_text()
    meta = json.loads((run / "mission.json").read_text())["ros2"]["robot_profile"]
    assert meta["sim_time"] is True  # the simulator's /clock was found
    assert "/zed/zed_node/rgb/color/rect/image" in meta["topics"]
    j = _journal(run)
    # frames at their waypoints (odometry in the culvert frame) and measured gimbal angles
    # with every close-up, near what was asked (the controller reaches its goals here)
    xs = [e["event"]["frame"]["x_m"] for e in j if e["type"] == "observation"]
    assert xs == pytest.approx([0.0, 5.0], abs=0.03)
    caps = [e["event"]["capture"] for e in j if e["type"] == "capture"]
    assert caps
    for c in caps:
        assert abs(c["pan_rad"] - c["requested_pan_rad"]) < 0.01
        assert abs(c["tilt_rad"] - c["requested_tilt_rad"]) < 0.01
    # the rig and the simulated drivers agree on the intrinsics: no warning
    assert not [e for e in j if e["type"] == "device_warning"]
    # the pre-flight asked the driver clients: streams alive, odometry alive
    pre = {c["name"]: c["ok"] for e in j if e["type"] == "preflight" for c in e["checks"]}
    assert pre.get("device.camera1.streams") is True and pre.get("device.base.odometry") is True
    assert doc["summary"]["closeups"] == len(caps)
    print(f"mission over the driver simulator: {wall:.1f} s wall")


def test_frames_are_taken_after_the_robot_settled(sim: Sim, tmp_path: Path) -> None:
    """A capture right after a move is the first pair stamped after the base settled: the
    same picture as one taken later at rest (a frame from during the walk would differ), and
    the close-up likewise after the gimbal settled, at the measured angles."""
    import numpy as np

    from culvert_vision.app.launch import scaled_rig
    from culvert_vision.app.profile import load_robot_profile
    from culvert_vision.config.rig import load_rig
    from culvert_vision.ros2.drivers import make_driver_robot
    from culvert_vision.ros2.graph import RosGraph

    sim.reset()
    rig = scaled_rig(load_rig(), float(SCALE))
    with RosGraph(DOMAIN) as graph:
        from rclpy.parameter import Parameter

        node = graph.create_node(
            "test_settle", parameter_overrides=[Parameter("use_sim_time", value=True)]
        )
        warnings: list[tuple[str, str]] = []
        robot = make_driver_robot(
            node,
            rig,
            load_robot_profile(sim.profile),
            sim_time=True,
            warn=lambda d, m: warnings.append((d, m)),
            state_dir=tmp_path,
        )
        robot.connect()
        try:
            moved = robot.base.move_to(2.0)
            settled = robot.camera1.ctx.motion.settled_ns  # type: ignore[attr-defined]
            a = robot.camera1.capture()
            assert a.stamp_s * 1e9 >= settled and moved.x_m == pytest.approx(2.0, abs=0.03)
            assert a.x_m == pytest.approx(moved.x_m, abs=1e-9)
            robot.clock.sleep(2.0)
            b = robot.camera1.capture()
            assert b.stamp_s > a.stamp_s
            np.testing.assert_array_equal(a.rgb, b.rgb)
            np.testing.assert_array_equal(a.depth, b.depth)
            assert np.isfinite(a.depth).mean() > 0.5  # the culvert wall in range
            cmd = robot.pan_tilt.command(0.5, -0.2)
            c = robot.camera2.capture()
            assert (c.pan_rad, c.tilt_rad) == pytest.approx((cmd.pan_rad, cmd.tilt_rad), abs=0.01)
            assert c.stamp_s * 1e9 >= robot.camera1.ctx.motion.settled_ns  # type: ignore[attr-defined]
            assert c.rgb.shape == (rig.camera2.height, rig.camera2.width, 3)
            # the clamp is ours, before the controller sees the goal
            far = robot.pan_tilt.command(3.0, 0.0)
            assert far.clamped and far.pan_rad == pytest.approx(rig.pan_limits_rad[1])
            _drivers_as_they_are(sim, robot, node, rig)
        finally:
            robot.safe_state()
            robot.disconnect()
    assert not warnings


def _set_params(node: Any, target: str, **values: Any) -> Any:
    """Set parameters of another node (one call), returning its results."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from culvert_vision.ros2.graph import wait_future

    cli = node.create_client(SetParameters, f"{target}/set_parameters")
    assert cli.wait_for_service(timeout_sec=10)
    req = SetParameters.Request()
    req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    return wait_future(cli.call_async(req), 10, "set parameters").results


def _drivers_as_they_are(sim: Sim, robot: Any, node: Any, rig: Any) -> None:
    """The behaviours of the drivers the clients rely on, over the graph."""
    import numpy as np
    from nav_msgs.msg import Odometry

    from culvert_vision.mission.hardware import HardwareFault
    from culvert_vision.ros2.drivers.config import JtcConfig
    from culvert_vision.ros2.drivers.jtc import JtcPanTilt

    # odometry republished into the culvert frame
    seen: list[Odometry] = []
    sub = node.create_subscription(Odometry, "/culvert/odom", seen.append, 10)
    deadline = time.monotonic() + 10
    while not seen and time.monotonic() < deadline:
        time.sleep(0.05)
    node.destroy_subscription(sub)
    assert seen and seen[-1].header.frame_id == "culvert"
    assert seen[-1].pose.pose.position.x == pytest.approx(robot.base.pose_x(), abs=0.05)
    # sideways drift (5 cm a metre walked) is corrected from odometry by further goals
    sim.set_params(lateral_drift_per_m=0.05)
    try:
        robot.base.move_to(5.0)
    finally:
        sim.set_params(lateral_drift_per_m=0.0)
    p = robot.base.pose_S()
    assert abs(p.y) <= 0.05 and p.x == pytest.approx(5.0, abs=0.03)  # 0.15 m without it
    # the ZED's openni_depth_mode: 16UC1 millimetres, read back as metres (1 mm steps)
    a = robot.camera1.capture()
    assert all(
        r.successful
        for r in _set_params(node, "/zed/zed_node", **{"depth.openni_depth_mode": True})
    )
    b = robot.camera1.capture()
    ok = np.isfinite(a.depth) & np.isfinite(b.depth)
    assert ok.mean() > 0.5 and np.abs(a.depth[ok] - b.depth[ok]).max() <= 0.0005 + 1e-6
    _set_params(node, "/zed/zed_node", **{"depth.openni_depth_mode": False})
    # Spinnaker's rule: the trigger source changes only with trigger_mode Off (we set On)
    (r,) = _set_params(node, "/flir_camera", trigger_source="Line0")
    assert not r.successful and "trigger_mode is Off" in r.reason
    # ros2_control clamps at the URDF limit and the controller does not check it: without a
    # goal tolerance it "succeeds" short of the target, with one it aborts; both are faults
    sim.set_params(gimbal_limit_scale=0.5)
    try:
        with pytest.raises(HardwareFault, match="reported success but /joint_states say"):
            robot.pan_tilt.command(0.9, 0.0)
        strict = JtcPanTilt(robot.pan_tilt.ctx, rig, JtcConfig(goal_tolerance_rad=0.01))
        strict.connect()
        with pytest.raises(HardwareFault, match=r"aborted .*GOAL_TOLERANCE_VIOLATED \(Aborted"):
            strict.command(-0.9, 0.0)
        strict.disconnect()
    finally:
        sim.set_params(gimbal_limit_scale=1.0)
    assert robot.pan_tilt.command(0.1, 0.1).pan_rad == pytest.approx(0.1)


def test_intrinsics_that_disagree_with_the_rig_are_a_journal_warning(
    sim: Sim, tmp_path: Path
) -> None:
    """A rig whose camera-1 focal length is 3 % off what the ZED publishes: one warning
    naming the topic, and the frames carry the driver's intrinsics."""
    import dataclasses

    from rclpy.parameter import Parameter

    from culvert_vision.app.launch import scaled_rig
    from culvert_vision.app.profile import load_robot_profile
    from culvert_vision.config.rig import load_rig
    from culvert_vision.geometry.camera import PinholeCamera
    from culvert_vision.ros2.drivers import make_driver_robot
    from culvert_vision.ros2.graph import RosGraph

    sim.reset()
    rig = scaled_rig(load_rig(), float(SCALE))
    c = rig.camera1
    off = dataclasses.replace(
        rig, camera1=PinholeCamera(c.width, c.height, c.fx * 1.03, c.fy, c.cx, c.cy)
    )
    warnings: list[tuple[str, str]] = []
    with RosGraph(DOMAIN) as graph:
        node = graph.create_node(
            "test_intrinsics", parameter_overrides=[Parameter("use_sim_time", value=True)]
        )
        robot = make_driver_robot(
            node,
            off,
            load_robot_profile(sim.profile),
            sim_time=True,
            warn=lambda d, m: warnings.append((d, m)),
            state_dir=tmp_path,
        )
        robot.connect()
        try:
            f = robot.camera1.capture()
            robot.camera1.capture()
        finally:
            robot.disconnect()
    assert f.camera.fx == pytest.approx(c.fx)  # the driver's, not the rig's
    assert len(warnings) == 1, warnings
    dev, msg = warnings[0]
    assert (
        dev == "camera1" and "/zed/zed_node/rgb/color/rect/camera_info" in msg and "(2.9 %)" in msg
    )  # relative to the rig


# -- faults over the graph --------------------------------------------------------------------


def test_camera_that_stops_streaming(sim: Sim, tmp_path: Path) -> None:
    """The ZED stops streaming once the robot walks (the first trajectory goal): the next
    frame, at the second waypoint, is a fault naming the topic."""
    sim.reset()
    sim.set_params(camera1_stop_at_goal=1)
    res = _run(sim.profile, tmp_path, DOMAIN)
    assert res.status == "interrupted"
    msg = _assert_faulted_safely(res.run_dir, "camera1", "stale")
    # both streams stop: the one whose last message is the older (depth is published first,
    # so by a few ms under load) may be the one named
    zed = ("/zed/zed_node/rgb/color/rect/image", "/zed/zed_node/depth/depth_registered")
    assert any(t in msg for t in zed), msg
    assert [
        e["event"]["frame"]["waypoint"] for e in _journal(res.run_dir) if e["type"] == "observation"
    ] == [0]
    sim.set_params(camera1_stop_at_goal=0, camera1_streaming=True)
    _resume_completes(sim, res.run_dir)


def test_gimbal_goal_the_controller_rejects(sim: Sim, tmp_path: Path) -> None:
    sim.reset()
    sim.set_params(gimbal_reject_goals=True)
    res = _run(sim.profile, tmp_path, DOMAIN)
    _assert_faulted_safely(
        res.run_dir,
        "pan_tilt",
        "/gimbal_trajectory_controller/follow_joint_trajectory",
        "rejected",
    )
    sim.set_params(gimbal_reject_goals=False)
    _resume_completes(sim, res.run_dir)


def test_trajectory_on_a_robot_that_is_not_claimed(sim: Sim, tmp_path: Path) -> None:
    """The driver accepts the goal and reports "Moving to goal"; odometry does not move, so the
    client stops it early (long before the goal's duration) and faults."""
    sim.reset()
    sim.set_params(spot_lease_lost_at_goal=2)  # the tablet takes the lease mid-mission
    res = _run(sim.profile, tmp_path, DOMAIN)
    # stopped early by the stall watch, or (a 40x simulator under load) by the driver's own
    # timeout a few wall seconds later: either way a base fault that names the cause
    _assert_faulted_safely(res.run_dir, "base", "not claimed, powered on and standing")
    sim.set_params(spot_lease_lost_at_goal=0)
    _resume_completes(sim, res.run_dir)  # connect claims the robot again


def test_trajectory_in_a_frame_the_driver_refuses(sim: Sim, tmp_path: Path) -> None:
    sim.reset()
    wrong = _write_profile(
        tmp_path / "wrong-frame.yaml", _profile_data(), base={"body_frame": "base_link"}
    )
    res = _run(wrong, tmp_path, DOMAIN)
    _assert_faulted_safely(res.run_dir, "base", "frame_id of target_pose must be 'body'")
    _resume_completes(sim, res.run_dir, sim.profile)  # resumed with the corrected profile
    assert "base_link" in (res.run_dir / "robot-profile.before-1.yaml").read_text()
    assert (res.run_dir / "robot-profile.yaml").read_text() == sim.profile.read_text()


def test_a_fired_frame_lost_on_the_way_is_fired_again(sim: Sim, tmp_path: Path) -> None:
    """Best effort loses a frame now and then: the capture fires again, the mission does not
    end at the first close-up."""
    sim.reset()
    sim.set_params(camera2_lose_fired=2)
    _assert_completed(_run(sim.profile, tmp_path, DOMAIN))


def test_triggered_frame_that_never_comes(sim: Sim, tmp_path: Path) -> None:
    sim.reset()
    sim.set_params(camera2_triggered_frames=False)
    t0 = time.monotonic()
    res = _run(sim.profile, tmp_path, DOMAIN)
    assert time.monotonic() - t0 < 60  # a timeout, not a hang
    _assert_faulted_safely(res.run_dir, "camera2", "/flir_camera/image_raw", "software trigger")
    sim.set_params(camera2_triggered_frames=True)
    _resume_completes(sim, res.run_dir)


def test_driver_that_dies_mid_mission(sim: Sim, tmp_path: Path) -> None:
    """The whole driver stack dies at the second trajectory goal; the mission faults within
    seconds (odometry stale), and resumes on a driver stack that is back."""
    dying = Bridge(sim.profile, DOMAIN_2, tmp_path / "dying.log", "die_at_goal=2")
    try:
        res = _run(sim.profile, tmp_path, DOMAIN_2)
        _assert_faulted_safely(res.run_dir, "base", "/odometry")
        assert dying.proc.wait(30) == 17, dying.log.read_text()
    finally:
        dying.stop()
    sim.reset()
    _resume_completes(sim, res.run_dir)


def test_odometry_that_jumps_back_is_a_fault_and_the_run_resumes(sim: Sim, tmp_path: Path) -> None:
    """spot_ros2 restarts while the robot walks (past 2.5 m): its odometry begins again at
    its origin. A fault, the safe state, the culvert frame re-anchored where the robot was,
    and the run resumes with its positions in the same frame."""
    sim.reset()
    sim.set_params(odometry_reset_at_m=2.5)
    res = _run(sim.profile, tmp_path, DOMAIN)
    msg = _assert_faulted_safely(res.run_dir, "base", "odometry jumped", "resume the run")
    assert "re-anchored at x = 2." in msg, msg
    anchor = json.loads((res.run_dir / "base-anchor.json").read_text())
    assert "driver restarted" in anchor["reanchored"]["why"]
    _resume_completes(sim, res.run_dir)
    j = _journal(res.run_dir)
    xs = [e["event"]["frame"]["x_m"] for e in j if e["type"] == "observation"]
    assert xs[-1] == pytest.approx(5.0, abs=0.05), xs  # the second waypoint where it belongs


def test_renamed_namespaces_need_no_code_change(tmp_path: Path, interfaces: None) -> None:
    """Every name comes from the profile: a Spot named spot1, the ZED under another camera
    name and an older wrapper, another camera node and controller, other joint names."""
    renamed = _write_profile(
        tmp_path / "renamed.yaml",
        _profile_data(),
        base={"spot_name": "spot1"},
        camera1={"node": "/front/zed_node", "names": "4.x"},
        camera2={"node": "/inspection/blackfly"},
        pan_tilt={
            "action": "/ptu_controller/follow_joint_trajectory",
            "joint_states": "/ptu/joint_states",
            "joints": ["ptu_pan", "ptu_tilt"],
        },
    )
    bridge = Bridge(renamed, DOMAIN_3, tmp_path / "renamed.log")
    try:
        res = _run(renamed, tmp_path, DOMAIN_3)
    finally:
        bridge.stop()
    _assert_completed(res)
    topics = json.loads((res.run_dir / "mission.json").read_text())["ros2"]["robot_profile"][
        "topics"
    ]
    assert "/spot1/odometry" in topics and "/front/zed_node/rgb/image_rect_color" in topics
    assert "/inspection/blackfly/image_raw" in topics
