"""``ros2 sim-mission --revisit`` (issue 21): a revisit of an aged smoke culvert flown over a
real ROS 2 graph makes the same change calls, and finds the same odometry offset, as the
in-process revisit (``inspect --revisit``) of the same earlier run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from like_ros_devices import fly_like_ros_devices

OPTS: dict[str, Any] = {"vlm": "sim-oracle", "camera_scale": 0.25, "length_m": 7.0}


def _calls(run_dir: Path) -> list[tuple[str, str]]:
    doc = json.loads((run_dir / "changes.json").read_text())
    return sorted((e["previous_finding"] or "new", e["status"]) for e in doc["entries"])


@pytest.fixture(scope="module")
def earlier(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The first inspection (in process, its report written) and the culvert a year on."""
    from culvert_vision.app import launch
    from culvert_vision.config.loader import load_model
    from culvert_vision.report import write_report
    from culvert_vision.sim.aging import age_scene
    from culvert_vision.sim.scene import SceneConfig, scene_config_yaml, scene_path

    out = tmp_path_factory.mktemp("revisit-ros2")
    first = out / "first"
    launch.start(launch.LaunchOptions.of(sim="smoke", seed=0, **OPTS), out, run_dir=first).run()
    write_report(first)
    cfg = load_model(scene_path("smoke"), SceneConfig)
    aged = out / "smoke-aged.yaml"
    aged.write_text(
        scene_config_yaml(
            age_scene(cfg, months=12, odometry_offset_m=0.4, odometry_scale_error=0.005)
        )
    )
    return {"out": out, "first": first, "aged": aged}


@pytest.mark.slow  # three smoke missions, one over ROS 2: about 40 s idle, 2 min under load
def test_revisit_over_ros2_makes_the_in_process_change_calls(
    interfaces: None, domain_id: int, earlier: dict[str, Path], tmp_path: Path
) -> None:
    from culvert_vision.app import launch
    from culvert_vision.report.changes import evaluate_changes, write_run_changes
    from culvert_vision.ros2.sim_mission import run_sim_mission

    opts = launch.LaunchOptions.of(
        sim=str(earlier["aged"]), seed=1, revisit=str(earlier["first"]), **OPTS
    )
    ref = tmp_path / "inproc"
    runner = fly_like_ros_devices(launch.start(opts, tmp_path, run_dir=ref))
    runner.run()
    assert runner.state.phase == "done"
    write_run_changes(ref)

    res = run_sim_mission(opts, tmp_path, domain_id=domain_id, run_dir=tmp_path / "ros")
    assert res.status == "completed" and not res.bridge_faults
    write_run_changes(res.run_dir)  # what `ros2 sim-mission --revisit` writes at the end

    assert _calls(res.run_dir) == _calls(ref)
    ev_ros, ev_ref = evaluate_changes(res.run_dir), evaluate_changes(ref)
    assert ev_ros["revisited"] == ev_ros["known"] > 0
    assert ev_ros["offset_error_m"] <= 0.1
    assert ev_ros["offset_found_m"] == pytest.approx(ev_ref["offset_found_m"], abs=1e-9)
    # the registration was journaled before the first close-up, over ROS 2 too
    types = [json.loads(line)["type"] for line in (res.run_dir / "journal.jsonl").open()]
    assert types.index("registration") < types.index("capture")
