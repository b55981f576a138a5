"""Field safety in a mission, on the simulator with a robot profile that asks for it: the
battery turns the robot back at the portal, a stuck foot stops it as a fault, pre-flight
refuses a flat battery, and each interrupted run resumes to the uninterrupted findings."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from culvert_vision.app.preflight import estimate_run_bytes
from culvert_vision.cli.main import build_app

SIM = {"pan_tilt": {"backend": "sim"}, "camera1": {"backend": "sim"}}
SIM |= {"camera2": {"backend": "sim"}, "lights": {"backend": "sim"}}


def profile(path: Path, base: dict[str, Any], **safety: float) -> Path:
    doc = {
        "name": "sim-field",
        "clock": "sim",
        "devices": {"base": {"backend": "sim", **base}, **SIM},
        "safety": safety,
    }
    path.write_text(yaml.safe_dump(doc))
    return path


def inspect(out: Path, robot: Path, *extra: str) -> tuple[int, str]:
    args = ["inspect", "--sim", "smoke", "--vlm", "sim-oracle", "--robot", str(robot)]
    args += ["--out", str(out), "--quiet", "--no-report", "--camera-scale", "0.25", *extra]
    res = CliRunner().invoke(build_app(), args)
    return res.exit_code, res.output


def resume(run: Path, *extra: str) -> tuple[int, str]:
    args = ["inspect", "--resume", str(run), "--quiet", "--no-report", *extra]
    res = CliRunner().invoke(build_app(), args)
    return res.exit_code, res.output


def journal(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run / "journal.jsonl").read_text().splitlines()]


def findings(run: Path) -> list[tuple[Any, ...]]:
    ff = json.loads((run / "findings.json").read_text())
    return sorted((f["id"], f["label"], round(f["x_m"] or -1, 6)) for f in ff["findings"])


def only_run(out: Path) -> Path:
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    return run


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[Any, ...]]:
    """The smoke mission uninterrupted, through the same guarded base."""
    d = tmp_path_factory.mktemp("ref")
    code, out = inspect(d / "runs", profile(d / "robot.yaml", {}, max_slip_m=0.3, max_step_m=4.0))
    assert code == 0, out
    return findings(only_run(d / "runs"))


@pytest.mark.slow
def test_low_battery_walks_back_to_the_portal_and_resumes_to_the_same_findings(
    tmp_path: Path, reference: list[tuple[Any, ...]]
) -> None:
    # 6 %/min: a charge (10 % above the return threshold) outlasts the rest of the smoke mission
    # on resume; its far single views are tiled when they resolve under half their patch.
    base = {"battery_start_percent": 50.0, "battery_drain_percent_per_min": 6.0}
    robot = profile(
        tmp_path / "robot.yaml",
        base,
        min_battery_percent=45.0,
        return_battery_percent=40.0,
        max_slip_m=0.3,
        max_step_m=4.0,
    )
    code, out = inspect(tmp_path / "runs", robot)
    run = only_run(tmp_path / "runs")
    assert code == 3, out  # ended early, resumable
    events = journal(run)
    kinds = [e["type"] for e in events]
    assert "battery_low" in kinds and "returned" in kinds
    low = next(e for e in events if e["type"] == "battery_low")["event"]
    assert low["percent"] < 40.0 <= low["threshold_percent"]
    back = next(e for e in events if e["type"] == "returned")["event"]
    assert abs(back["x_m"]) < 0.05  # at the entrance portal
    after = kinds[kinds.index("battery_low") :]
    assert "observation" not in after and "capture" not in after  # no inspection moves after
    summary = json.loads((run / "findings.json").read_text())["summary"]
    assert summary["status"] == "aborted: battery"
    captured = sum(1 for k in kinds if k == "capture")
    assessed = [e for e in events if e["type"] == "assessment"]
    assert captured >= 1 and len(assessed) >= 1  # what was done is kept and assessed
    # Recharged (a new process starts its battery full again): resume completes the mission.
    code, out = resume(run)
    assert code == 0, out
    assert findings(run) == reference


@pytest.mark.slow
def test_a_stuck_foot_stops_the_robot_as_a_fault_and_resumes_once_fixed(
    tmp_path: Path, reference: list[tuple[Any, ...]]
) -> None:
    robot = profile(tmp_path / "robot.yaml", {"stuck_at_m": 3.0}, max_slip_m=0.3, max_step_m=4.0)
    code, out = inspect(tmp_path / "runs", robot)
    run = only_run(tmp_path / "runs")
    assert code == 3, out
    events = journal(run)
    fault = next(e for e in events if e["type"] == "fault")
    assert fault["event"]["device"] == "base" and "stuck foot" in fault["event"]["message"]
    kinds = [e["type"] for e in events]
    assert kinds.index("safe_state") > kinds.index("fault")
    assert json.loads((run / "findings.json").read_text())["summary"]["status"] == "interrupted"
    # The same profile again would be stuck again; the operator frees the foot and says so.
    code, out = resume(run)
    assert code == 3 and "stuck foot" in out, out
    freed = profile(tmp_path / "freed.yaml", {}, max_slip_m=0.3, max_step_m=4.0)
    code, out = resume(run, "--robot", str(freed))
    assert code == 0, out
    assert findings(run) == reference
    assert any(
        "resumed with the robot profile" in w for e in journal(run) for w in e.get("warnings", [])
    )


def test_preflight_refuses_a_flat_battery_before_any_motion(tmp_path: Path) -> None:
    robot = profile(
        tmp_path / "robot.yaml",
        {"battery_start_percent": 30.0},
        min_battery_percent=45.0,
        return_battery_percent=40.0,
    )
    code, out = inspect(tmp_path / "runs", robot)
    assert code == 2 and "battery" in out and "45" in out, out
    assert not (tmp_path / "runs").exists()  # the CLI leaves no run folder per refused try
    # the API keeps the record: the refused pre-flight, and no motion
    from culvert_vision.app import launch
    from culvert_vision.errors import PreflightError

    opts = launch.LaunchOptions.of(
        sim="smoke", vlm="sim-oracle", robot=str(robot), camera_scale=0.25
    )
    run = tmp_path / "api"
    with pytest.raises(PreflightError, match="battery"):
        launch.setup_and_check(launch.build_mission(opts, run))
    kinds = [e["type"] for e in journal(run)]
    assert "preflight" in kinds
    assert not {"observation", "capture", "battery_low"} & set(kinds)


def test_a_return_threshold_above_the_start_threshold_is_a_config_error(tmp_path: Path) -> None:
    robot = profile(
        tmp_path / "robot.yaml", {}, min_battery_percent=30.0, return_battery_percent=40.0
    )
    code, out = inspect(tmp_path / "runs", robot)
    assert code == 2 and "return_battery_percent" in out, out


def test_disk_estimate_bounds_a_real_run_folder(tmp_path: Path) -> None:
    code, out = inspect(tmp_path / "runs", profile(tmp_path / "robot.yaml", {}))
    assert code == 0, out
    run = only_run(tmp_path / "runs")
    size = sum(p.stat().st_size for p in run.rglob("*") if p.is_file())
    m = json.loads((run / "mission.json").read_text())
    c1, c2 = m["rig"]["camera1"], m["rig"]["camera2"]
    n = len(journal(run)[0]["waypoints_m"])
    est = estimate_run_bytes(n, c1["width"] * c1["height"], c2["width"] * c2["height"])
    assert size <= est <= 6 * size, (size, est)
