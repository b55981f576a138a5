"""The launch options: grouped by concern, checked once when made (a bad value names its
flag), taken from the flags' flat names, recorded in mission.json as groups, and read back
from either form (run folders written before the groups are flat)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from culvert_vision.app import launch
from culvert_vision.app.options import FLAT, GROUPS, LaunchOptions
from culvert_vision.errors import ConfigError, InputError
from culvert_vision.runfolder import encode

OLD_RUN = Path(__file__).parents[1] / "runfolder" / "data" / "v0.1.0-smoke"


def test_every_flat_name_maps_to_one_field_of_one_group() -> None:
    fields = {(g, f) for g, tp in GROUPS.items() for f in tp.__dataclass_fields__}
    assert sorted(FLAT.values()) == sorted(fields)  # one flat name per field, none shared
    opts = LaunchOptions.of(sim="culvert-110", vlm="sim-oracle", robot="sim", length_m=20.0)
    assert (opts.robot.scene, opts.vlm.backend, opts.robot.profile) == (
        "culvert-110",
        "sim-oracle",
        "sim",
    )
    assert opts.mission.length_m == 20.0 and opts.flat()["length_m"] == 20.0
    assert LaunchOptions.of(**opts.flat()) == opts
    with pytest.raises(ConfigError, match=r"unknown launch option\(s\) \['lenght_m'\].*length_m"):
        LaunchOptions.of(lenght_m=3.0)


@pytest.mark.parametrize(
    ("flat", "flag"),
    [
        ({"lookahead_m": -1.0}, "--lookahead"),
        ({"length_m": 0.0}, "--length"),
        ({"next_frame": "sometimes"}, "--next-frame"),
        ({"camera_scale": 2.0}, "--camera-scale"),
        ({"oracle_miss_rate": 1.5}, "--oracle-miss-rate"),
        ({"sweep_waypoints": 0}, "--sweep-waypoints"),
        ({"oracle_false_alarm_rate": -0.5}, "--oracle-false-alarm-rate"),
    ],
)
def test_a_bad_value_is_refused_when_the_options_are_made(flat: dict, flag: str) -> None:
    with pytest.raises(InputError, match=flag):
        LaunchOptions.of(**flat)
    with pytest.raises(InputError, match=flag):  # a change is checked too
        LaunchOptions().replace(**flat)


def test_false_alarms_are_a_mean_a_frame_not_a_probability() -> None:
    # benchmarks/mission_time.py draws 2.5 a frame (Poisson mean) to get ~3.9 ROIs a waypoint
    assert LaunchOptions.of(oracle_false_alarm_rate=2.5).vlm.oracle_false_alarm_rate == 2.5


def test_the_length_is_checked_against_the_scene_it_flies() -> None:
    opts = LaunchOptions.of(sim="smoke", length_m=500.0)
    with pytest.raises(InputError, match=r"--length.*scene smoke"):
        launch.check_launch(opts, launch.load_scene_for(opts)[0])


def test_mission_json_records_the_groups_and_reads_them_back(tmp_path: Path) -> None:
    opts = LaunchOptions.of(
        sim="smoke", vlm="sim-oracle", seed=4, sim_faults={"camera2.capture": 3}, revisit="x"
    )
    record = json.loads(json.dumps(encode(opts)))
    assert set(record) == {"robot", "vlm", "mission", "output"}
    assert record["robot"]["sim_faults"] == {"camera2.capture": 3}
    assert LaunchOptions.from_record(record) == opts


def test_an_old_flat_record_reads_back() -> None:
    """A v0.1.0 run folder: flat options and one prompt for both roles."""
    opts = launch.launch_of(OLD_RUN)
    assert (opts.robot.scene, opts.vlm.backend, opts.mission.seed) == ("smoke", "sim-oracle", 3)
    assert opts.robot.camera_scale == 0.25 and opts.mission.waypoint_spacing_m == 5.0
    assert opts.vlm.proposal_prompt is None is opts.vlm.assessment_prompt
    flat = json.loads((OLD_RUN / "mission.json").read_text())["launch"]
    flat["prompt"] = "proposal-paper"
    again = LaunchOptions.from_record(flat)
    assert again.vlm.proposal_prompt == again.vlm.assessment_prompt == "proposal-paper"
    with pytest.raises(ConfigError, match=r"mission.json: launch.camera_scale: expected a number"):
        LaunchOptions.from_record({**flat, "camera_scale": "big"})
