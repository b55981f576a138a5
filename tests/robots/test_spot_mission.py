"""Missions with the spot-sdk base (the real bosdyn-client against the stand-in) and the
simulator's cameras, gimbal and lights, built by the composition root from the shipped
``spot-sdk-sim`` profile: a smoke mission completes with findings, and a failed pre-flight
ends it before anything moves."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from spot_missions import (
    ROBOT_COMMANDS,
    assert_no_credentials,
    findings,
    journal,
    run_mission,
    standin_server,
)

pytest.importorskip("bosdyn.client", reason="needs the [spot] extra")


def test_smoke_mission_with_the_sdk_base_completes(
    mission_files: Callable[[Any], Any], tmp_path: Path
) -> None:
    s = standin_server()
    try:
        runner = run_mission(mission_files(s), tmp_path / "runs")
        status, rows = findings(runner.run_dir)
        assert status == "completed" and len(rows) >= 3
        kinds = [r.kind for r in s.robot.log if r.accepted]
        assert kinds[:2] == ["power_on", "stand"] and kinds.count("trajectory") > 5
        assert s.robot.lease_owner is None and s.robot.motors == "off"  # tidied up
        pre = [e for e in journal(runner.run_dir) if e.get("type") == "preflight"]
        assert pre, "the pre-flight is journaled"
        text = json.dumps(pre)
        for name in ("authenticated", "time_sync", "lease", "estop", "battery"):
            assert f"device.base.{name}" in text
        assert (runner.run_dir / "spot-sdk-anchor.json").exists()
        assert_no_credentials(runner.run_dir)
    finally:
        s.stop()


def test_preflight_refuses_a_low_battery_before_anything_moves(
    mission_files: Callable[[Any], Any], tmp_path: Path
) -> None:
    from culvert_vision.errors import PreflightError

    s = standin_server()
    try:
        s.robot.set_battery(12.0)
        with pytest.raises(PreflightError, match="battery"):
            run_mission(mission_files(s), tmp_path / "runs")
        assert not any(r.kind in ("power_on", *ROBOT_COMMANDS) for r in s.robot.log), s.robot.log
        assert s.robot.lease_owner is None  # returned on the way out
    finally:
        s.stop()


def test_a_lease_held_elsewhere_ends_inspect_with_one_line(
    mission_files: Callable[[Any], Any], tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from culvert_vision.cli.main import build_app

    s = standin_server()
    try:
        s.robot.revoke_lease("tablet", "operator")
        opts = mission_files(s)
        args = ["inspect", "--sim", "smoke", "--robot", opts.robot.profile, "--rig", opts.robot.rig]
        res = CliRunner().invoke(build_app(), [*args, "--out", str(tmp_path / "runs")])
        assert res.exit_code == 2, res.output
        assert "held by tablet / operator" in res.output and "Traceback" not in res.output
        assert s.robot.lease_owner == ("tablet", "operator")
        assert not any(r.kind in ("power_on", *ROBOT_COMMANDS) for r in s.robot.log)
    finally:
        s.stop()
