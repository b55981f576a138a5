"""A custom rig (another axial speed, another camera-2 mount) flown over ROS 2 is the rig
``inspect`` flies: the same mission config (its peek policy follows the speed), the same
findings and field time, and the run folder records exactly that rig."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from like_ros_devices import fly_like_ros_devices

SCALE = 0.25


def _rig(tmp_path: Path) -> Path:
    from culvert_vision.config.rig import default_rig_path

    doc = yaml.safe_load(Path(default_rig_path()).read_text())
    doc["name"] = "fast-low-mount"
    doc["base"]["axial_speed_m_s"] = 0.6
    doc["camera2"]["position_m"] = [0.09, 0.0, 0.03]
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _doc(run_dir: Path, name: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((run_dir / name).read_text())
    return data


def test_a_custom_rig_flies_the_same_over_ros2_as_in_process(
    interfaces: None, domain_id: int, tmp_path: Path
) -> None:
    from culvert_vision.app import launch
    from culvert_vision.ros2.sim_mission import run_sim_mission
    from culvert_vision.runfolder import rig_of_run

    # 25 s answers: at 0.6 m/s a 5 m peek and back (16.7 s) hides them, at 0.3 m/s (33 s) not
    opts = launch.LaunchOptions.of(
        sim="smoke",
        vlm="sim-oracle",
        oracle_latency_s=25.0,
        seed=3,
        camera_scale=SCALE,
        rig=str(_rig(tmp_path)),
    )
    ref = tmp_path / "inproc"
    # the ROS 2 devices neither aim ahead nor walk through frames: nor does the reference
    fly_like_ros_devices(launch.start(opts, tmp_path, run_dir=ref)).run()
    res = run_sim_mission(opts, tmp_path, domain_id=domain_id, run_dir=tmp_path / "ros")
    assert res.status == "completed" and not res.bridge_faults

    for run in (ref, res.run_dir):
        cfg = _doc(run, "mission.json")["config"]
        assert cfg["peek_min_latency_s"] == pytest.approx(2 * 5.0 / 0.6)
        rig, note = rig_of_run(run)
        assert note is None and rig == launch.load_rig_for(opts)
        assert rig.base_speed_m_s == 0.6
    ros, inproc = _doc(res.run_dir, "findings.json"), _doc(ref, "findings.json")
    assert ros["findings"] and ros["findings"] == inproc["findings"]
    assert ros["summary"]["sim_time_s"] == pytest.approx(inproc["summary"]["sim_time_s"], abs=1e-6)

    # and the speed is what set the field time: the default rig's speed, same mount, is slower
    slow = opts.replace(rig=None)
    fly_like_ros_devices(launch.start(slow, tmp_path, run_dir=tmp_path / "slow")).run()
    t_slow = _doc(tmp_path / "slow", "findings.json")["summary"]["sim_time_s"]
    assert t_slow > ros["summary"]["sim_time_s"] + 5.0
