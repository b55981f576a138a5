"""Missions with the spot-sdk base (the real bosdyn-client against the stand-in) and the
simulator's cameras, gimbal and lights, built by the composition root from the shipped
``spot-sdk-sim`` profile: a smoke mission completes with findings; a fault mid-mission (E-Stop,
lease revoked, power fault, a robot that stops answering) ends with a stopped robot and the
fault journaled, and ``--resume`` reaches the findings of an uninterrupted run."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from spot_helpers import PASSWORD, USER

pytest.importorskip("bosdyn.client", reason="needs the [spot] extra")

CONFIGS = Path(__file__).resolve().parents[2] / "src" / "culvert_vision" / "configs"
ROBOT_COMMANDS = ("stand", "sit", "stop", "trajectory", "safe_power_off")


@pytest.fixture
def mission_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[[Any], Any]:
    """The shipped profile pointed at a stand-in, fast; a rig whose gimbal settles at once."""
    monkeypatch.setenv("BOSDYN_CLIENT_USERNAME", USER)
    monkeypatch.setenv("BOSDYN_CLIENT_PASSWORD", PASSWORD)
    rig = (CONFIGS / "rig" / "spot-zed2i-blackfly.yaml").read_text()
    for a, b in (("slew_deg_s: 60.0", "slew_deg_s: 3000.0"), ("settle_s: 5.0", "settle_s: 0.02")):
        assert a in rig
        rig = rig.replace(a, b)
    (tmp_path / "rig.yaml").write_text(rig.replace("axial_speed_m_s: 0.3", "axial_speed_m_s: 3.0"))

    def options(standin: Any) -> Any:
        from culvert_vision.app.launch import LaunchOptions

        prof = (CONFIGS / "robots" / "spot-sdk-sim.yaml").read_text()
        for a, b in (
            ("port: 50051", f"port: {standin.port}"),
            ("ca_file: spot-standin/ca.pem", f"ca_file: {standin.ca_path}"),
            ("max_speed_m_s: 0.3", "max_speed_m_s: 3.0"),
            ("renew_every_s: 0.5", "renew_every_s: 0.3\n    poll_s: 0.03\n    rpc_timeout_s: 0.6"),
        ):
            assert a in prof
            prof = prof.replace(a, b)
        prof = prof.replace(
            "    safe_state: stop", "    safe_state: stop\n    estop_timeout_s: 2.0"
        )
        # the simulated gimbal and cameras spend wall time too (clock: wall): keep it short
        fast = "{backend: sim, mech_settle_s: 0.0, camera1_capture_s: 0.0, camera2_capture_s: 0.0}"
        assert "  pan_tilt: {backend: sim}" in prof
        prof = prof.replace("  pan_tilt: {backend: sim}", f"  pan_tilt: {fast}")
        path = tmp_path / f"spot-{standin.port}.yaml"
        path.write_text(prof)
        return LaunchOptions(
            sim="smoke",
            vlm="sim-oracle",
            oracle_latency_s=0.0,
            robot=str(path),
            rig=str(tmp_path / "rig.yaml"),
            camera_scale=0.25,
        )

    return options


def standin_server() -> Any:
    from culvert_vision.robots.spot_sdk.standin.server import StandinServer

    return StandinServer(username=USER, password=PASSWORD, lease_stale_s=1.0).start()


def findings(run_dir: Path) -> tuple[str, list[tuple[str, str, float]]]:
    doc = json.loads((run_dir / "findings.json").read_text())
    rows = [(f["id"], str(f.get("label")), round(float(f["x_m"]), 2)) for f in doc["findings"]]
    return doc["summary"]["status"], sorted(rows)


def journal(run_dir: Path) -> list[dict[str, Any]]:
    lines = (run_dir / "journal.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def assert_no_credentials(run_dir: Path) -> None:
    for f in run_dir.rglob("*"):
        if f.is_file():
            data = f.read_bytes()
            assert PASSWORD.encode() not in data, f
            assert USER.encode() not in data, f


def run_mission(opts: Any, out: Path, on_progress: Any = None) -> Any:
    from culvert_vision.app import launch

    runner = launch.start(opts, out, on_progress=on_progress)
    runner.run()
    return runner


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


FAULTS = {
    # fault: (inject, what the journal says, how the operator fixes it)
    "estop": ("engage_estop", "E-Stop engaged", "release_estop"),
    "lease": ("revoke_lease", "lease was lost", "release_lease_holder"),
    "power": ("inject_power_fault", "power fault", "clear_power_fault"),
    "hang": ("stop_answering", "stopped answering", "resume_answering"),
}


@pytest.fixture(scope="module")
def reference_findings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return {}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_fault_mid_mission_stops_the_robot_and_resume_reaches_the_same_findings(
    fault: str,
    mission_files: Callable[[Any], Any],
    tmp_path: Path,
    reference_findings: dict[str, Any],
) -> None:
    from culvert_vision.app import launch

    inject, said, fix = FAULTS[fault]
    if "rows" not in reference_findings:  # one uninterrupted run for every fault
        s0 = standin_server()
        try:
            r0 = run_mission(mission_files(s0), tmp_path / "reference")
        finally:
            s0.stop()
        reference_findings["rows"] = findings(r0.run_dir)
    ref_status, ref_rows = reference_findings["rows"]
    assert ref_status == "completed"

    s = standin_server()
    try:
        fired: list[float] = []

        def strike(runner: Any) -> None:  # after the first close-up, while the mission works
            if not fired and len(runner.state.captures) >= 1:
                fired.append(time.monotonic())
                getattr(s.robot, inject)()

        r1 = run_mission(mission_files(s), tmp_path / "runs", on_progress=strike)
        assert fired
        status, _ = findings(r1.run_dir)
        assert status == "interrupted", [e.get("event") for e in journal(r1.run_dir)[-5:]]
        faults = [e for e in journal(r1.run_dir) if e.get("type") == "fault"]
        assert faults and said in json.dumps(faults[0]), [f.get("event") for f in faults]
        # the robot is still: told to stop, or (not answering) stopped by its trajectory's end
        deadline = time.monotonic() + 2.0
        while s.robot.is_moving():
            assert time.monotonic() < deadline, "the robot kept walking"
            time.sleep(0.02)
        last = next(r for r in reversed(s.robot.log) if r.kind in ROBOT_COMMANDS)
        if fault == "hang":
            tr = s.robot.trajectory
            assert tr is None or tr.status in ("timed_out", "at_goal")
        else:
            assert last.kind == "stop", last
        assert_no_credentials(r1.run_dir)

        # the operator fixes it; a hung robot's old link must lapse first (E-Stop, lease)
        getattr(s.robot, fix)()
        if fault == "hang":
            t0 = time.monotonic()
            while s.robot.advance() and (s.robot.motors != "off" or not s.robot.lease_is_stale()):
                assert time.monotonic() - t0 < 10
                time.sleep(0.05)
        r2 = launch.resume(r1.run_dir)
        r2.run()
        again = [e for e in journal(r1.run_dir) if e.get("type") == "fault"][1:]
        assert not again, [e.get("event") for e in again]
        assert findings(r1.run_dir) == (ref_status, ref_rows)
        assert s.robot.lease_owner is None and s.robot.motors == "off"
        assert_no_credentials(r1.run_dir)
    finally:
        s.stop()
