"""The spot-sdk base in a robot profile: the shipped profile loads, misplaced or mistyped
options are errors naming the file and the key, the safety block supplies the thresholds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from culvert_vision.errors import ConfigError


def _profile(tmp_path: Path, base: str, safety: str = "") -> Path:
    p = tmp_path / "spot.yaml"
    p.write_text(
        "name: t\nclock: wall\ndevices:\n"
        f"  base: {{backend: spot-sdk, host: 127.0.0.1{base}}}\n"
        "  pan_tilt: {backend: sim}\n  camera1: {backend: sim}\n"
        "  camera2: {backend: sim}\n  lights: {backend: sim}\n" + safety
    )
    return p


def _build_base(path: Path) -> Any:
    from culvert_vision.app.devices import BuildContext, device_factory
    from culvert_vision.app.profile import load_robot_profile
    from culvert_vision.config import load_rig
    from culvert_vision.mission.hardware import WallClock

    profile = load_robot_profile(str(path))
    ctx = BuildContext(
        rig=load_rig(), clock=WallClock(), profile=profile, length_m=12.0, run_dir=path.parent
    )
    spec = profile.spec("base")
    return device_factory("base", spec.backend, ctx)(spec, ctx)


def test_the_shipped_profile_names_the_sdk_base() -> None:
    from culvert_vision.app.profile import load_robot_profile

    p = load_robot_profile("spot-sdk-sim")
    assert p.spec("base").backend == "spot-sdk" and p.clock == "wall"
    assert all(p.spec(r).backend == "sim" for r in ("pan_tilt", "camera1", "camera2", "lights"))
    assert p.safety.min_battery_percent == 30


def test_safety_block_supplies_the_thresholds(tmp_path: Path) -> None:
    pytest.importorskip("bosdyn.client", reason="needs the [spot] extra")
    safety = "safety: {min_battery_percent: 45, max_step_m: 1.5, max_slip_m: 0.2}\n"
    base = _build_base(_profile(tmp_path, ", max_speed_m_s: 0.5", safety))
    cfg = base.config
    assert (cfg.min_battery_percent, cfg.max_step_m, cfg.slip_tolerance_m) == (45, 1.5, 0.2)
    assert cfg.max_speed_m_s == 0.5
    assert base.culvert_length_m == 12.0  # the mission's length
    assert base.anchor_path == tmp_path / "spot-sdk-anchor.json"
    assert not base.is_connected  # a factory connects nothing


@pytest.mark.parametrize(
    ("base", "message"),
    [
        (", max_step_m: 2.0", r"devices\.base\.max_step_m: .*set safety\.max_step_m instead"),
        (", max_sped_m_s: 0.5", r"devices\.base\.max_sped_m_s: .*did you mean 'max_speed_m_s'"),
        (", max_speed_m_s: -1", r"devices\.base\.max_speed_m_s: Input should be greater than 0"),
        (", estop: maybe", r"devices\.base\.estop: Input should be 'register' or"),
        (", command_horizon_s: 1.0, renew_every_s: 1.5", "renew_every_s .* must be shorter"),
        (", ca_file: /nonexistent/ca.pem", "CA file /nonexistent/ca.pem does not exist"),
    ],
)
def test_profile_errors_name_the_file_and_key(tmp_path: Path, base: str, message: str) -> None:
    pytest.importorskip("bosdyn.client", reason="needs the [spot] extra")
    path = _profile(tmp_path, base)
    with pytest.raises(ConfigError, match=message) as info:
        _build_base(path)
    assert str(path) in str(info.value)
