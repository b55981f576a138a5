"""The FLIR PTU gimbal (``flir_ptu_driver``: JointState commands on ``/ptu/cmd``, angles on
``/joint_states``) beside the joint_trajectory_controller: the shipped ``spot-ros2-zed-ptu``
profile runs the smoke mission against the driver simulator serving the PTU's interface, in
another process; a PTU that rests short of its target (its limits) is a fault."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

pytestmark = pytest.mark.slow  # a driver simulator process and a mission: ~1 min loaded

DOMAIN = 72 + os.getpid() % 11  # the suite's other ROS 2 tests use 40..70 and 100..232


def _profile(path: Path) -> Path:
    from culvert_vision.ros2.drivers.profile import load_driver_profile

    d: dict[str, Any] = yaml.safe_load(load_driver_profile("spot-ros2-zed-ptu").source)
    dev = d["devices"]
    dev["camera1"] |= {"stale_after_s": 5.0, "pair_timeout_s": 8.0}
    dev["camera2"] |= {"trigger_timeout_s": 8.0}
    dev["base"] |= {"stale_after_s": 5.0, "max_clock_skew_s": 600.0, "stall_s": 10.0}
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def ptu_sim(interfaces: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    tmp = tmp_path_factory.mktemp("ptu")
    profile = _profile(tmp / "profile.yaml")
    cmd = [sys.executable, "-m", "culvert_vision.cli.main", "ros2", "bridge"]
    cmd += ["--profile", str(profile), "--scene", "smoke", "--camera-scale", "0.25"]
    cmd += ["--rate", "10", "--domain-id", str(DOMAIN)]
    proc = subprocess.Popen(cmd, stdout=(tmp / "bridge.log").open("w"), stderr=subprocess.STDOUT)
    try:
        yield profile
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_the_ptu_profile_runs_the_smoke_mission(ptu_sim: Path, tmp_path: Path) -> None:
    from culvert_vision.app.launch import LaunchOptions
    from culvert_vision.ros2.sim_mission import run_sim_mission

    opts = LaunchOptions.of(
        sim=None, vlm="offline", seed=0, length_m=10.0, robot=str(ptu_sim), waypoint_spacing_m=5.0
    )
    t0 = time.monotonic()
    res = run_sim_mission(
        opts, tmp_path, domain_id=DOMAIN, run_dir=tmp_path / "run", timeout_s=180.0
    )
    assert res.status == "completed", [(o.status, o.message) for o in res.outcomes]
    j = [json.loads(line) for line in (res.run_dir / "journal.jsonl").open()]
    caps = [e["event"]["capture"] for e in j if e["type"] == "capture"]
    assert caps and not [e for e in j if e["type"] == "fault"]
    for c in caps:  # the PTU reached what was asked (measured on /joint_states)
        assert abs(c["pan_rad"] - c["requested_pan_rad"]) < 0.01
        assert abs(c["tilt_rad"] - c["requested_tilt_rad"]) < 0.01
    meta = json.loads((res.run_dir / "mission.json").read_text())["ros2"]["robot_profile"]
    assert "/ptu/cmd" in meta["topics"] and meta["control_msgs"] is None
    print(f"PTU smoke mission: {time.monotonic() - t0:.1f} s wall")


def test_a_ptu_that_rests_short_of_its_target_is_a_fault(ptu_sim: Path) -> None:
    """The unit stops at its limits (limits_enabled): a command beyond them is not reached."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from culvert_vision.app.profile import load_robot_profile
    from culvert_vision.config.rig import load_rig
    from culvert_vision.mission.hardware import HardwareFault
    from culvert_vision.ros2.driver_sim import SIM_NODE
    from culvert_vision.ros2.drivers import make_driver_robot
    from culvert_vision.ros2.graph import RosGraph, wait_future

    rig = load_rig(None)
    with RosGraph(DOMAIN) as graph:
        # the simulator's clock: the PTU's angles are stamped on it
        node = graph.create_node(
            "test_ptu_client", parameter_overrides=[Parameter("use_sim_time", value=True)]
        )
        robot = make_driver_robot(node, rig, load_robot_profile(ptu_sim), sim_time=True)
        ptu = robot.pan_tilt
        ptu.connect()
        try:
            assert ptu.command(0.2, -0.1).pan_rad == pytest.approx(0.2, abs=0.01)
            params = node.create_client(SetParameters, f"/{SIM_NODE}/set_parameters")
            assert params.wait_for_service(timeout_sec=10)
            req = SetParameters.Request()
            req.parameters = [Parameter("fault.gimbal_limit_scale", value=0.5).to_parameter_msg()]
            wait_future(params.call_async(req), 10, "set faults")
            try:
                with pytest.raises(HardwareFault, match=r"the PTU rests at .* short of"):
                    ptu.command(0.9 * rig.pan_limits_rad[1], 0.0)
            finally:
                req.parameters = [
                    Parameter("fault.gimbal_limit_scale", value=1.0).to_parameter_msg()
                ]
                wait_future(params.call_async(req), 10, "set faults")
        finally:
            ptu.disconnect()
