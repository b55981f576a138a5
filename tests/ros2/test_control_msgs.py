"""A Kilted-shaped joint_trajectory_controller (control_msgs 6.x, built into its own install
tree from upstream's text): the mission completes when the profile says
``devices.pan_tilt.control_msgs: kilted``, and with the default (``jazzy``) the pre-flight
names the mismatch and the key to change (issue 25). The driver simulator (another process)
serves the controller; slow (each mission is a process of its own: one generation a process).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

pytestmark = pytest.mark.slow

DOMAIN = 60 + os.getpid() % 11  # the suite's other ROS 2 tests use 40..50 and 100..232


def _profile(path: Path, control_msgs: str | None, discovery_timeout_s: float = 20.0) -> Path:
    from culvert_vision.ros2.drivers.profile import load_driver_profile

    d: dict[str, Any] = yaml.safe_load(load_driver_profile("spot-ros2-zed-flir").source)
    dev = d["devices"]
    dev["camera1"] |= {"stale_after_s": 10.0, "pair_timeout_s": 20.0}
    dev["camera2"] |= {"trigger_timeout_s": 20.0}
    dev["base"] |= {"stale_after_s": 10.0, "max_clock_skew_s": 600.0}
    if control_msgs is not None:
        dev["pan_tilt"]["control_msgs"] = control_msgs
    d["graph"] = {"discovery_timeout_s": discovery_timeout_s}
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "culvert_vision.cli.main", *args]


@pytest.fixture(scope="module")
def kilted_driver(interfaces: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    from culvert_vision.ros2 import build_interfaces

    build_interfaces.ensure_tree("control_msgs_kilted")  # once, before two processes race
    tmp = tmp_path_factory.mktemp("kilted")
    profile = _profile(tmp / "profile.yaml", None)
    cmd = _cli("ros2", "bridge", "--profile", str(profile), "--scene", "smoke")
    cmd += ["--camera-scale", "0.25", "--rate", "10", "--domain-id", str(DOMAIN)]
    cmd += ["--control-msgs", "kilted"]
    proc = subprocess.Popen(cmd, stdout=(tmp / "bridge.log").open("w"), stderr=subprocess.STDOUT)
    try:
        _wait_for_the_driver(tmp / "bridge.log")
        yield tmp
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _wait_for_the_driver(log: Path) -> None:
    """Until the simulator serves its graph: each test's mission then finds it at once (the
    mismatch test's short discovery timeout is the pre-flight's wait, not the start-up's)."""
    from rcl_interfaces.srv import SetParameters

    from culvert_vision.ros2.driver_sim import SIM_NODE
    from culvert_vision.ros2.graph import RosGraph

    with RosGraph(DOMAIN) as graph:
        node = graph.create_node("test_wait_for_driver")
        cli = node.create_client(SetParameters, f"/{SIM_NODE}/set_parameters")
        try:
            assert cli.wait_for_service(timeout_sec=90), log.read_text()
        finally:
            node.destroy_client(cli)


def _inspect(profile: Path, out: Path) -> subprocess.CompletedProcess[str]:
    cmd = _cli("ros2", "inspect", "--profile", str(profile), "--length", "5")
    cmd += ["--waypoint-spacing", "5", "--domain-id", str(DOMAIN), "--out", str(out)]
    cmd += ["--no-report"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=400)


def test_a_kilted_controller_is_spoken_when_the_profile_says_so(
    kilted_driver: Path, tmp_path: Path
) -> None:
    r = _inspect(_profile(tmp_path / "kilted.yaml", "kilted"), tmp_path / "runs")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (run,) = list((tmp_path / "runs").iterdir())
    j = [json.loads(line) for line in (run / "journal.jsonl").open()]
    caps = [e for e in j if e["type"] == "capture"]
    assert caps and not [e for e in j if e["type"] == "fault"]
    meta = json.loads((run / "mission.json").read_text())["ros2"]["robot_profile"]
    assert meta["control_msgs"] == "kilted"


def test_a_jazzy_profile_against_a_kilted_controller_names_the_mismatch(
    kilted_driver: Path, tmp_path: Path
) -> None:
    # the controller is on the graph (the fixture waited for it): 6 s to find it, not 20
    r = _inspect(_profile(tmp_path / "jazzy.yaml", None, 6.0), tmp_path / "runs")
    text = " ".join((r.stdout + r.stderr).split())
    assert r.returncode == 2, text[-3000:]
    assert "device.pan_tilt.control_msgs" in text
    assert "speaks control_msgs kilted" in text and "the profile says jazzy" in text
    assert "set devices.pan_tilt.control_msgs: kilted" in text
