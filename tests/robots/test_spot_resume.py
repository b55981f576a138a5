"""A fault mid-mission with the spot-sdk base (E-Stop, lease revoked, power fault, a robot
that stops answering) ends with a stopped robot and the fault journaled, and ``--resume``
reaches the findings of an uninterrupted run."""

from __future__ import annotations

import json
import time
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
            assert tr is None or tr.status in ("timed_out", "at_goal"), tr
        else:
            assert last.kind == "stop", last
        assert_no_credentials(r1.run_dir)

        # the operator fixes it; a hung robot's old link must lapse first (E-Stop, lease)
        getattr(s.robot, fix)()
        if fault == "hang":
            t0 = time.monotonic()
            while s.robot.advance() and (s.robot.motors != "off" or not s.robot.lease_is_stale()):
                assert time.monotonic() - t0 < 10, (s.robot.motors, s.robot.lease_owner)
                time.sleep(0.05)
        r2 = launch.resume(r1.run_dir)
        r2.run()
        pre = [e for e in journal(r1.run_dir) if e.get("type") == "preflight"]
        assert len(pre) == 2 and "device.base.lease" in json.dumps(pre[1]), pre  # checked again
        again = [e for e in journal(r1.run_dir) if e.get("type") == "fault"][1:]
        assert not again, [e.get("event") for e in again]
        # the same findings and verdicts, each within 2 cm along the barrel: the robot a
        # fault stopped is walked back to the journal's last pose and, like a real one, stops
        # within the runner's 2 cm pose tolerance, not to the micrometre of the reference run
        # (under load a finding at 7.975 m once rounded the other way)
        status2, rows2 = findings(r1.run_dir)
        types = [e.get("type") for e in journal(r1.run_dir)]
        assert status2 == ref_status, types
        assert [r[:2] for r in rows2] == [r[:2] for r in ref_rows], types
        assert [r[2] for r in rows2] == pytest.approx([r[2] for r in ref_rows], abs=0.02)
        assert s.robot.lease_owner is None and s.robot.motors == "off", (
            s.robot.lease_owner,
            s.robot.motors,
        )
        assert_no_credentials(r1.run_dir)
    finally:
        s.stop()
