"""The smoke mission over a real ROS 2 graph: the same findings as ``inspect --sim``, and a
goal canceled mid-mission leaves a journal that resumes to them."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from like_ros_devices import fly_like_ros_devices

SCALE = 0.25  # both cameras at a quarter of their resolution: the same mission, lighter topics


def _opts() -> Any:
    from culvert_vision.app.launch import LaunchOptions

    return LaunchOptions.of(sim="smoke", vlm="sim-oracle", seed=3, camera_scale=SCALE)


def _findings(run_dir: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((run_dir / "findings.json").read_text())
    return doc


def _types(run_dir: Path) -> list[str]:
    return [json.loads(line)["type"] for line in (run_dir / "journal.jsonl").open()]


@pytest.fixture(scope="module", autouse=True)
def tiles_at_a_quarter_scale() -> Iterator[None]:
    """This module's missions fly the tiling rule on the quarter-scale cameras themselves (not
    at the rig's own resolution, as ``--camera-scale`` runs do), so that the smoke scene has
    tiles a few mm apart taken from one pose for the resume cases."""
    from culvert_vision.app import launch

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(launch, "scaled_plan_fn", lambda _scale: None)
        yield


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The in-process mission, as ``culvert-vision inspect --sim smoke`` runs it."""
    from culvert_vision.app import launch

    run_dir = tmp_path_factory.mktemp("inproc") / "run"
    runner = launch.start(_opts(), run_dir.parent, run_dir=run_dir)
    # The ROS 2 devices neither start a slew and return nor walk through a frame (issue 26's
    # optional AimsAhead / WalksThrough): fly the in-process robot without them too, so the
    # two missions must agree to the microsecond.
    fly_like_ros_devices(runner).run()
    assert _findings(run_dir)["summary"]["status"] == "completed"
    return run_dir


def test_smoke_mission_over_ros2_gives_the_same_findings(
    interfaces: None, domain_id: int, reference: Path, tmp_path: Path
) -> None:
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from culvert_vision.ros2.graph import RosGraph
    from culvert_vision.ros2.names import RosNames
    from culvert_vision.ros2.qos import latched, reliable
    from culvert_vision.ros2.sim_mission import run_sim_mission

    # An outside observer on the same domain (its own context), as RViz or Foxglove would be.
    n = RosNames()
    seen: dict[str, list[Any]] = {"markers": [], "findings": [], "odom": [], "events": []}
    with RosGraph(domain_id) as watch:
        w = watch.create_node("observer")
        w.create_subscription(MarkerArray, n.markers, seen["markers"].append, latched(1))
        w.create_subscription(String, n.findings, seen["findings"].append, latched(1))
        w.create_subscription(Odometry, n.culvert_odom, seen["odom"].append, latched(1))
        w.create_subscription(String, n.events, seen["events"].append, reliable(100))
        res = run_sim_mission(_opts(), tmp_path, domain_id=domain_id, run_dir=tmp_path / "ros")
        deadline = time.monotonic() + 5
        while not (seen["findings"] and seen["markers"]) and time.monotonic() < deadline:
            time.sleep(0.05)
    assert res.status == "completed" and not res.bridge_faults
    assert [o.status for o in res.outcomes] == ["succeeded"] * len(res.outcomes)
    assert len(res.outcomes) == 2  # one InspectWaypoint goal per smoke waypoint
    steps = {(k, step) for k, step, _p, _d in res.feedback}
    assert {(0, "visit"), (1, "done")} <= steps

    ros, ref = _findings(res.run_dir), _findings(reference)
    assert ros["findings"], "the smoke mission found nothing"
    # bit-identical findings: same frames, close-ups (sha256), boxes, positions, labels
    assert ros["findings"] == ref["findings"]
    assert ros["summary"]["status"] == "completed"
    assert ros["summary"]["sim_time_s"] == pytest.approx(ref["summary"]["sim_time_s"], abs=1e-6)
    assert _types(res.run_dir) == _types(reference)
    # what an observer saw on the graph
    assert json.loads(seen["findings"][-1].data)["findings"] == ros["findings"]
    last = seen["markers"][-1].markers
    assert {m.ns for m in last} >= {"rois", "roi_ids", "viewpoints"}
    assert all(m.header.frame_id == n.ccf_frame for m in last if m.ns)
    labelled = {m.text for m in last if m.ns == "roi_ids"}
    assert any(f["id"] in t for f in ros["findings"] if f["label"] for t in labelled)
    assert seen["odom"] and seen["odom"][-1].header.frame_id == n.ccf_frame
    assert any(json.loads(e.data)["step"] == "progress" for e in seen["events"])
    # the last goal's result carries the findings too
    assert {f["id"] for f in res.outcomes[-1].findings} == {
        f["id"] for f in ros["findings"] if f["waypoint"] == 1
    }


def test_cancel_mid_mission_leaves_a_resumable_journal(
    interfaces: None, domain_id: int, reference: Path, tmp_path: Path
) -> None:
    from culvert_vision.ros2.sim_mission import run_sim_mission

    run_dir = tmp_path / "ros"
    res = run_sim_mission(
        _opts(),
        tmp_path,
        domain_id=domain_id,
        run_dir=run_dir,
        cancel=lambda k, step, progress: k == 1,  # the first feedback of waypoint 1
    )
    assert [o.status for o in res.outcomes] == ["succeeded", "canceled"]
    assert "--resume" in res.outcomes[1].message
    assert _findings(run_dir)["summary"]["status"] == "interrupted"
    journal = [json.loads(line) for line in (run_dir / "journal.jsonl").open()]
    assert any(e["type"] == "fault" for e in journal)
    n_before = len(journal)

    resumed = run_sim_mission(None, tmp_path, domain_id=domain_id, resume=run_dir)
    assert resumed.status == "completed"
    journal = [json.loads(line) for line in (run_dir / "journal.jsonl").open()]
    # the resume's pre-flight (passed), then the resume itself
    assert [e["type"] for e in journal[n_before : n_before + 2]] == ["preflight", "resume"]
    assert journal[n_before]["ok"] is True
    # nothing captured twice, and the same findings as the uninterrupted mission
    caps = [e["event"]["capture"]["stop_id"] for e in journal if e["type"] == "capture"]
    assert len(caps) == len(set(caps))
    doc = _findings(run_dir)
    assert doc["summary"]["status"] == "completed"
    assert doc["findings"] == _findings(reference)["findings"]


def test_a_resume_over_ros2_between_two_closeups_from_one_pose_takes_the_second_from_it(
    interfaces: None, domain_id: int, reference: Path, tmp_path: Path
) -> None:
    """Where a cancel lands depends on timing; a crash between two tiles taken from one pose
    (the in-process mission's folder cut there: the two missions are bit-identical) resumed
    over the graph: the simulated robot behind the bridge stands where the journal last saw
    it, so the second tile is taken from the same pose and the findings are the same."""
    from culvert_vision.ros2.sim_mission import run_sim_mission
    from resume_cases import captures, crash_between_closeups_from_one_pose

    run_dir = tmp_path / "crash"
    stop_id, x_m = crash_between_closeups_from_one_pose(reference, run_dir)
    resumed = run_sim_mission(None, tmp_path, domain_id=domain_id, resume=run_dir)
    assert resumed.status == "completed"
    caps = captures(run_dir)
    assert caps[stop_id]["x_m"] == pytest.approx(x_m, abs=1e-9)
    assert sorted(caps) == sorted(captures(reference))
    assert _findings(run_dir)["findings"] == _findings(reference)["findings"]


def test_robot_mode_drives_a_robot_that_is_already_on_the_graph(
    interfaces: None, domain_id: int, tmp_path: Path
) -> None:
    """No scene on the inspection side: the robot (here the smoke simulator behind its bridge,
    in another ROS context) is found on the graph, as a robot driver would be."""

    from culvert_vision.app.launch import scaled_rig
    from culvert_vision.config.rig import load_rig
    from culvert_vision.ros2.bridge import BRIDGE_NODE, SimBridge
    from culvert_vision.ros2.graph import RosGraph
    from culvert_vision.ros2.sim_mission import run_sim_mission
    from culvert_vision.sim.robot import make_sim_robot
    from culvert_vision.sim.scene import load_scene

    robot = make_sim_robot(load_scene("smoke"), scaled_rig(load_rig(), SCALE), seed=3)
    opts = _opts().replace(sim=None, vlm="offline", length_m=10.0, waypoint_spacing_m=5.0)
    with RosGraph(domain_id) as robot_side:
        bridge = SimBridge(robot_side.create_node(BRIDGE_NODE), robot).start()
        res = run_sim_mission(opts, tmp_path, domain_id=domain_id, external_bridge=True)
        bridge.close()
    assert res.status == "completed", [o.message for o in res.outcomes]
    doc = _findings(res.run_dir)
    assert doc["scene"] is None and doc["summary"]["status"] == "completed"
    assert doc["summary"]["waypoints"] == 2
    assert not (res.run_dir / "truth.json").exists()  # a robot has no ground truth


@pytest.mark.slow
def test_bridge_in_another_process_gives_the_same_findings(
    interfaces: None, domain_id: int, reference: Path, tmp_path: Path
) -> None:
    """Two processes, as on a robot: 'culvert-vision ros2 bridge' serves the simulator, the
    inspection node and executive run here."""
    import signal
    import subprocess
    import sys

    from culvert_vision.ros2.sim_mission import run_sim_mission

    cmd = [sys.executable, "-m", "culvert_vision.cli.main", "ros2", "bridge", "--scene", "smoke"]
    cmd += ["--seed", "3", "--camera-scale", str(SCALE), "--domain-id", str(domain_id)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        res = run_sim_mission(
            _opts(), tmp_path, domain_id=domain_id, run_dir=tmp_path / "ros", external_bridge=True
        )
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            log, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            log, _ = proc.communicate()
    assert res.status == "completed", log
    assert _findings(res.run_dir)["findings"] == _findings(reference)["findings"]
    assert proc.returncode == 0, log


def test_a_serving_node_takes_goals_from_another_context(
    interfaces: None, domain_id: int, reference: Path, tmp_path: Path
) -> None:
    """--serve: no executive in the node's process; an operator's client sends the goals."""
    import threading

    from culvert_vision.ros2.sim_mission import run_sim_mission, send_goal

    stop = threading.Event()
    box: dict[str, Any] = {}

    def serve() -> None:
        try:
            box["res"] = run_sim_mission(
                _opts(), tmp_path, domain_id=domain_id, run_dir=tmp_path / "ros", serve=stop
            )
        except BaseException as exc:  # surfaced below
            box["exc"] = exc

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        first = send_goal(0, domain_id=domain_id, timeout_s=120)
        rest = send_goal(-1, domain_id=domain_id, timeout_s=120)
    finally:
        th.join(timeout=60)
        stop.set()
    assert "exc" not in box, box.get("exc")
    assert (first.status, rest.status) == ("succeeded", "succeeded")
    assert first.visited >= 1 and rest.rois >= first.rois
    assert box["res"].status == "completed"  # the node returned once the mission was done
    assert _findings(box["res"].run_dir)["findings"] == _findings(reference)["findings"]
