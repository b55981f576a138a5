"""The spot-sdk base on the real bosdyn-client against the TLS gRPC stand-in: connect, walk,
odometry, the watchdog, and every fault ending with a stopped robot and a clear HardwareFault."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from spot_helpers import FAST, PASSWORD, USER

from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.robots.spot_sdk.frames import SE2

pytest.importorskip("bosdyn.client", reason="needs the [spot] extra")

ROBOT_COMMANDS = ("stand", "sit", "stop", "trajectory", "safe_power_off")


def last_robot_command(standin: Any) -> Any:
    return next(r for r in reversed(standin.robot.log) if r.kind in ROBOT_COMMANDS)


def owned_by_us(standin: Any) -> bool:
    owner = standin.robot.lease_owner
    return owner is not None and owner[0].startswith("culvert-vision") and owner[1] == USER


def fault_during_walk(base: Any, inject: Callable[[], None], to_x: float = 12.0) -> HardwareFault:
    """Walk, inject a fault 0.4 s in, return the HardwareFault the walk raised."""
    base.connect()
    base.ensure_standing()
    timer = threading.Timer(0.4, inject)
    timer.start()
    try:
        with pytest.raises(HardwareFault) as info:
            base.move_to(to_x)
    finally:
        timer.join()
    return info.value


def wait_until_still(standin: Any, within_s: float) -> float:
    t0 = time.monotonic()
    while standin.robot.is_moving():
        assert time.monotonic() - t0 < within_s, "the robot kept walking"
        time.sleep(0.02)
    return time.monotonic() - t0


def test_the_real_sdk_connects_walks_and_reads_odometry(standin: Any, make_base: Any) -> None:
    from culvert_vision.robots.spot_sdk.checks import first_failure, spot_preflight

    base = make_base(culvert_length_m=6.0)
    start = standin.robot.pose
    base.connect()
    checks = spot_preflight(base.status(), min_battery_percent=30)
    assert first_failure(checks) is None, checks
    assert owned_by_us(standin)  # the lease is ours
    assert standin.robot.motors == "off"  # connect moves nothing
    assert base.pose_x() == pytest.approx(0.0, abs=1e-6)

    res = base.move_to(8.0)  # beyond the culvert: clamped to its length, in 3 m steps
    assert res.x_m == pytest.approx(6.0, abs=0.05)
    assert [b.target_m for b in base.last_bounds] == pytest.approx([3.0, 6.0], abs=0.01)
    assert base.last_bounds[0].reasons == ("culvert", "max_step")
    assert base.last_bounds[-1].final
    # the body walked along its start heading, in odom
    ahead = start * SE2(6.0, 0.0, 0.0)
    assert (standin.robot.pose.x, standin.robot.pose.y) == pytest.approx(
        (ahead.x, ahead.y), abs=0.05
    )
    T_odom_body, T_S_body = base.odometry()
    assert T_odom_body.x == pytest.approx(standin.robot.pose.x, abs=1e-6)
    assert T_S_body.x == pytest.approx(res.x_m)

    back = base.move_to(1.0)
    assert back.x_m == pytest.approx(1.0, abs=0.05)
    kinds = [r.kind for r in standin.robot.log if r.accepted]
    assert kinds[:2] == ["power_on", "stand"] and "trajectory" in kinds
    # the watchdog: every trajectory ends within the horizon of when it was sent
    trajs = [r for r in standin.robot.log if r.kind == "trajectory"]
    assert len(trajs) > 6  # renewed while walking
    assert all(0 < r.end_time_robot_s - r.t_robot_s <= 1.0 + 0.05 for r in trajs)
    assert 90 < (base.battery_percent() or 0) <= 95

    base.disconnect()
    assert standin.robot.motors == "off"
    assert standin.robot.lease_owner is None  # returned
    assert base.teardown_failures() == []  # every release step succeeded
    assert not standin.robot.estop_endpoints  # our E-Stop endpoint released


def test_velocity_limit_is_the_profiles(standin: Any, make_base: Any) -> None:
    base = make_base(max_speed_m_s=1.0)
    base.connect()
    base.ensure_standing()
    t0 = time.monotonic()
    base.move_to(2.0)
    assert time.monotonic() - t0 >= 2.0 * 0.95  # 2 m at 1 m/s


def test_lateral_offset_and_heading_are_corrected(standin: Any, make_base: Any) -> None:
    base = make_base()
    base.connect()
    with standin.robot.lock:  # the body drifted 8 cm left and turned 6 degrees
        standin.robot.pose = standin.robot.pose * SE2(0.0, 0.08, math.radians(6))
    assert base.pose_S().y == pytest.approx(0.08, abs=1e-6)
    base.move_to(2.0)
    p = base.pose_S()
    assert p.x == pytest.approx(2.0, abs=0.05)
    assert abs(p.y) < 0.005 and abs(p.yaw) < 0.005


def test_watchdog_a_mission_that_dies_leaves_a_robot_that_stops(
    standin: Any, make_base: Any
) -> None:
    base = make_base()
    base.connect()
    base.ensure_standing()
    assert base.T_odom_S is not None
    from culvert_vision.robots.spot_sdk.frames import axis_goal_in_odom

    base.motion.send_trajectory(axis_goal_in_odom(base.T_odom_S, 15.0))  # then the process "dies"
    t_sent = time.monotonic()
    time.sleep(0.1)
    assert standin.robot.is_moving()
    wait_until_still(standin, within_s=2.0)
    assert time.monotonic() - t_sent <= 1.0 + 0.3  # the horizon, and the stand-in's step
    assert standin.robot.trajectory is not None
    assert standin.robot.trajectory.status == "timed_out"
    assert base.pose_x() < 2.0 * 1.05  # at most a horizon's walk at 2 m/s


def test_estop_mid_walk(standin: Any, make_base: Any) -> None:
    base = make_base()
    fault = fault_during_walk(base, standin.robot.engage_estop)
    assert "E-Stop engaged" in str(fault) and "--resume" in str(fault)
    base.stop()  # the mission's safe state
    assert last_robot_command(standin).kind == "stop"
    assert not standin.robot.is_moving()
    base.disconnect()
    assert standin.robot.lease_owner is None


def test_lease_revoked_mid_walk(standin: Any, make_base: Any) -> None:
    base = make_base()
    fault = fault_during_walk(base, standin.robot.revoke_lease)
    assert "lease was lost" in str(fault) and "tablet" in str(fault)
    with pytest.raises(HardwareFault, match="lease"):
        base.stop()  # refused: the tablet owns the robot now
    assert last_robot_command(standin).kind == "stop"
    wait_until_still(standin, within_s=1.5)  # our last trajectory lapses by itself
    base.disconnect()
    assert standin.robot.lease_owner == ("tablet", "operator")  # theirs, untouched


def test_power_fault_mid_walk_cuts_power_at_the_end(standin: Any, make_base: Any) -> None:
    base = make_base()
    fault = fault_during_walk(base, standin.robot.inject_power_fault)
    assert "power fault" in str(fault)
    base.stop()  # motors are off: the robot refuses the stop, and is still
    assert last_robot_command(standin).kind == "stop"
    assert not standin.robot.is_moving()
    base.disconnect()
    offs = [r for r in standin.robot.log if r.kind == "power_off"]
    assert offs and offs[-1].accepted  # cut_immediately, not a safe power off
    assert not any(r.kind == "safe_power_off" for r in standin.robot.log)
    assert standin.robot.lease_owner is None


def test_robot_fault_mid_walk(standin: Any, make_base: Any) -> None:
    base = make_base()
    fault = fault_during_walk(base, standin.robot.inject_behavior_fault)
    assert "robot fault" in str(fault) and "CAUSE_FALL" in str(fault)
    base.stop()
    assert last_robot_command(standin).kind == "stop"
    assert not standin.robot.is_moving()


def test_a_robot_that_stops_answering_stops_by_itself(standin: Any, make_base: Any) -> None:
    base = make_base()
    t0 = time.monotonic()
    fault = fault_during_walk(base, standin.robot.stop_answering)
    assert "stopped answering" in str(fault)
    wait_until_still(standin, within_s=1.5)
    assert standin.robot.trajectory is not None
    assert standin.robot.trajectory.status == "timed_out"  # the end time, not a command
    with pytest.raises(HardwareFault, match="stopped answering"):
        base.stop()
    t1 = time.monotonic()
    base.disconnect()  # bounded, even with nobody answering
    assert time.monotonic() - t1 < 8.0
    # the lease left on the robot is said, not swallowed (the next client meets it)
    assert any(f.startswith("return the body lease") for f in base.teardown_failures())
    assert time.monotonic() - t0 < 15.0


def test_slip_stops_the_walk(standin: Any, make_base: Any) -> None:
    base = make_base()
    base.connect()
    base.ensure_standing()
    standin.robot.set_slip(0.2)  # a stuck foot: odometry lags the command
    with pytest.raises(HardwareFault, match="lags the command") as info:
        base.move_to(3.0)
    assert "slip" in str(info.value)
    assert last_robot_command(standin).kind == "stop"
    assert last_robot_command(standin).accepted
    assert not standin.robot.is_moving()


def test_a_lease_held_elsewhere_is_named_and_taken_only_when_asked(
    standin: Any, make_base: Any
) -> None:
    standin.robot.revoke_lease("tablet", "operator")
    with pytest.raises(HardwareFault, match=r"held by tablet / operator.*take_lease"):
        make_base().connect()
    base = make_base(take_lease=True)
    base.connect()
    assert owned_by_us(standin)


def test_estop_require_external_refuses_without_one(standin: Any, make_base: Any) -> None:
    with pytest.raises(HardwareFault, match="no E-Stop endpoint is active"):
        make_base(estop="require-external").connect()
    assert standin.robot.motors == "off"


def test_an_active_external_estop_is_used(spot_env: dict[str, str]) -> None:
    from culvert_vision.robots.spot_sdk.backend import SpotSdkBase
    from culvert_vision.robots.spot_sdk.config import SpotSdkConfig
    from culvert_vision.robots.spot_sdk.standin.server import running_standin

    with running_standin(username=USER, password=PASSWORD, external_estop=True) as s:
        cfg = SpotSdkConfig(
            host=s.host, port=s.port, ca_file=s.ca_path, estop="require-external", **FAST
        )
        base = SpotSdkBase(cfg, culvert_length_m=5.0, environ=spot_env)
        base.connect()
        try:
            assert set(s.robot.estop_endpoints) == {"tablet"}  # none registered by us
            assert base.status().estop_endpoint_active
            base.move_to(1.0)
        finally:
            base.disconnect()


def test_anchor_file_keeps_the_culvert_frame_across_processes(
    standin: Any, make_base: Any, tmp_path: Path
) -> None:
    anchor = tmp_path / "run" / "spot-anchor.json"
    first = make_base(anchor_path=anchor)
    first.connect()
    first.move_to(3.0)
    first.disconnect()
    assert anchor.exists()
    second = make_base(anchor_path=anchor)  # a resumed mission
    second.connect()
    assert second.pose_x() == pytest.approx(3.0, abs=0.05)
    second.disconnect()
    fresh = make_base()  # without the anchor, where it stands is the start
    fresh.connect()
    assert fresh.pose_x() == pytest.approx(0.0, abs=1e-6)


def test_credentials_never_reach_logs_or_messages(
    standin: Any, make_base: Any, spot_env: dict[str, str], caplog: pytest.LogCaptureFixture
) -> None:
    from culvert_vision.robots.spot_sdk.backend import SpotSdkBase
    from culvert_vision.robots.spot_sdk.config import SpotCredentials, SpotSetupError

    caplog.set_level(logging.DEBUG)
    base = make_base()
    base.connect()
    base.move_to(1.0)
    base.disconnect()
    bad = SpotSdkBase(
        base.config,
        culvert_length_m=5.0,
        environ={**spot_env, "BOSDYN_CLIENT_PASSWORD": PASSWORD + "-wrong"},
    )
    with pytest.raises(SpotSetupError, match="refused the login") as info:
        bad.connect()
    assert PASSWORD not in str(info.value) and USER not in str(info.value)
    assert PASSWORD not in caplog.text and USER not in caplog.text
    assert "GetAuthToken" not in caplog.text  # bosdyn's request dumps are held back
    creds = SpotCredentials.from_env(spot_env)
    assert PASSWORD not in repr(creds) and PASSWORD not in str(creds)
    with pytest.raises(SpotSetupError, match="BOSDYN_CLIENT_PASSWORD"):
        SpotSdkBase(base.config, culvert_length_m=5.0, environ={}).connect()


def test_unreachable_robot_is_a_clear_fault(spot_cfg: Any, spot_env: dict[str, str]) -> None:
    from culvert_vision.robots.spot_sdk.backend import SpotSdkBase

    cfg = spot_cfg().model_copy(update={"port": 1})
    with pytest.raises(HardwareFault, match=r"cannot authenticate to 127\.0\.0\.1:1 "):
        SpotSdkBase(cfg, culvert_length_m=5.0, environ=spot_env).connect()


def test_safe_state_sit_stops_then_sits(standin: Any, make_base: Any) -> None:
    base = make_base(safe_state="sit")
    base.connect()
    base.stop()  # never moved: nothing of ours to stop
    assert not [r for r in standin.robot.log if r.kind in ROBOT_COMMANDS]
    base.move_to(1.0)
    base.stop()
    kinds = [r.kind for r in standin.robot.log if r.kind in ROBOT_COMMANDS]
    assert kinds[-2:] == ["stop", "sit"] and not standin.robot.standing
    base.move_to(2.0)  # stands up again for the next move
    assert base.pose_x() == pytest.approx(2.0, abs=0.05)


def test_a_blocked_path_is_a_fault_naming_where(standin: Any, make_base: Any) -> None:
    base = make_base()
    fault = fault_during_walk(base, standin.robot.set_blocked)
    assert "path blocked" in str(fault) and "--resume" in str(fault)
    assert last_robot_command(standin).kind == "stop"
    assert not standin.robot.is_moving()


def test_a_call_sent_into_a_hang_is_never_carried_out(standin: Any) -> None:
    """The robot answers again while a call sent during the hang is still waiting: the call
    fails, and the robot does not act on it (a late lease call renewed a dead link's lease,
    and the resume that followed found the body lease held)."""
    import bosdyn.client
    from bosdyn.client.exceptions import RpcError
    from bosdyn.client.lease import LeaseClient

    sdk = bosdyn.client.create_standard_sdk("hang-probe", cert_resource_glob=str(standin.ca_path))
    robot = sdk.create_robot(standin.host)
    robot.update_secure_channel_port(standin.port)
    robot.authenticate(USER, PASSWORD, timeout=5.0)
    lease_client = robot.ensure_client(LeaseClient.default_service_name)
    standin.robot.stop_answering()
    timer = threading.Timer(0.5, standin.robot.resume_answering)
    timer.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(RpcError):
            lease_client.acquire(timeout=5.0)
    finally:
        timer.join()
    assert 0.4 < time.monotonic() - t0 < 4.0  # it ended when the robot came back, as lost
    assert standin.robot.lease_owner is None  # never granted
    assert lease_client.acquire(timeout=5.0) is not None  # a call sent now is carried out
    robot.shutdown()
