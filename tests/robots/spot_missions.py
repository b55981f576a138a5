"""Helpers of the mission tests with the spot-sdk base: the shipped profile pointed at a
stand-in, the run folder's findings and journal, the credentials grep."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from spot_helpers import PASSWORD, USER

CONFIGS = Path(__file__).resolve().parents[2] / "src" / "culvert_vision" / "configs"
ROBOT_COMMANDS = ("stand", "sit", "stop", "trajectory", "safe_power_off")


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
