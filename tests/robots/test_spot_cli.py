"""``culvert-vision spot check`` and ``spot walk`` with the real SDK against the stand-in."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from spot_helpers import PASSWORD, USER
from spot_missions import CONFIGS
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app

pytest.importorskip("bosdyn.client", reason="needs the [spot] extra")


def run(args: list[str], env: dict[str, str]) -> Any:
    return CliRunner().invoke(build_app(), args, env=env)


def link(s: Any) -> list[str]:
    return ["--host", s.host, "--port", str(s.port), "--ca", str(s.ca_path)]


def test_check_reports_every_item_and_takes_nothing(standin: Any, spot_env: dict[str, str]) -> None:
    res = run(["spot", "check", *link(standin), "--json"], spot_env)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["ok"] is True
    names = [c["name"] for c in doc["checks"]]
    assert names == [
        "authenticated",
        "time_sync",
        "lease",
        "estop",
        "estop_endpoint",
        "faults",
        "battery",
    ]
    assert doc["status"]["motor_power"] == "off"
    assert doc["status"]["clock_skew_s"] == pytest.approx(standin.robot.clock_offset_s, abs=0.05)
    assert standin.robot.lease_owner is None  # a check takes no lease
    assert not [r for r in standin.robot.log if r.accepted]  # and commands nothing
    assert PASSWORD not in res.output and USER not in res.output


def test_check_exits_2_naming_what_fails(standin: Any, spot_env: dict[str, str]) -> None:
    standin.robot.set_battery(12.0)
    res = run(["spot", "check", *link(standin)], spot_env)
    assert res.exit_code == 2
    assert "battery" in res.output and "12 %" in res.output
    standin.robot.set_battery(90.0)
    standin.robot.revoke_lease("tablet", "operator")
    res = run(["spot", "check", *link(standin), "--json"], spot_env)
    assert res.exit_code == 2
    assert "lease" in res.stderr and "tablet" in res.stderr
    assert json.loads(res.stdout)["ok"] is False
    assert run(["spot", "check", *link(standin), "--take-lease"], spot_env).exit_code == 0


def test_check_without_credentials_or_with_a_wrong_login(standin: Any) -> None:
    res = run(["spot", "check", *link(standin)], {})
    assert res.exit_code == 2 and "BOSDYN_CLIENT_USERNAME" in res.output
    wrong = {"BOSDYN_CLIENT_USERNAME": USER, "BOSDYN_CLIENT_PASSWORD": "nope"}
    res = run(["spot", "check", *link(standin)], wrong)
    assert res.exit_code == 2 and "refused the login" in res.output


def test_walk_prints_odometry_before_and_after(standin: Any, spot_env: dict[str, str]) -> None:
    res = run(["spot", "walk", "--distance", "1.5", "--speed", "1.5", *link(standin)], spot_env)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["moved_m"] == pytest.approx(1.5, abs=0.05)
    assert doc["before"]["x_S"] == pytest.approx(0.0, abs=1e-6)
    moved_odom = (
        (doc["after"]["odom"]["x"] - doc["before"]["odom"]["x"]) ** 2
        + (doc["after"]["odom"]["y"] - doc["before"]["odom"]["y"]) ** 2
    ) ** 0.5
    assert moved_odom == pytest.approx(1.5, abs=0.05)
    assert standin.robot.motors == "off" and standin.robot.lease_owner is None  # tidied up
    # and backwards, in bounded steps
    res = run(
        ["spot", "walk", "--distance", "-2", "--speed", "2", "--max-step", "1", *link(standin)],
        spot_env,
    )
    doc = json.loads(res.stdout)
    assert doc["moved_m"] == pytest.approx(-2.0, abs=0.05) and len(doc["steps"]) == 2


def test_walk_refuses_on_a_failed_preflight(standin: Any, spot_env: dict[str, str]) -> None:
    standin.robot.set_battery(10.0)
    res = run(["spot", "walk", "--distance", "1", *link(standin)], spot_env)
    assert res.exit_code == 2 and "pre-flight check 'battery' failed" in res.output
    assert not any(r.kind in ("power_on", "trajectory") for r in standin.robot.log)


def test_check_and_walk_read_the_robot_profile(
    standin: Any, spot_env: dict[str, str], tmp_path: Path
) -> None:
    prof = (CONFIGS / "robots" / "spot-sdk-sim.yaml").read_text()
    prof = prof.replace("port: 50051", f"port: {standin.port}")
    prof = prof.replace("ca_file: spot-standin/ca.pem", f"ca_file: {standin.ca_path}")
    prof = prof.replace("min_battery_percent: 30", "min_battery_percent: 97")
    path = tmp_path / "spot.yaml"
    path.write_text(prof)
    res = run(["spot", "check", "--robot", str(path)], spot_env)
    assert res.exit_code == 2 and "below the profile's minimum 97 %" in res.output
    res = run(["spot", "check", "--robot", str(path), "--min-battery", "20"], spot_env)
    assert res.exit_code == 0, res.output  # a flag given wins over the profile
    res = run(
        ["spot", "walk", "--robot", str(path), "--distance", "0.6", "--min-battery", "20"], spot_env
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["moved_m"] == pytest.approx(0.6, abs=0.05)
    res = run(["spot", "check", "--robot", "sim"], spot_env)
    assert res.exit_code == 2 and "not 'spot-sdk'" in res.output
    assert run(["spot", "check"], spot_env).exit_code == 2  # no robot named at all


def test_check_leaves_a_powered_robot_as_it_found_it(
    standin: Any, spot_env: dict[str, str]
) -> None:
    standin.robot.power_on()  # the tablet powered it
    time.sleep(0.3)
    assert run(["spot", "check", *link(standin)], spot_env).exit_code == 0
    standin.robot.advance()
    assert standin.robot.motors == "on"
    assert not [r for r in standin.robot.log if r.kind in ("power_off", "safe_power_off")]
