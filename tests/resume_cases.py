"""Shared by the in-process and ROS 2 resume tests: a crash emulated between two close-ups the
robot took from one pose (the second without moving: tiles of one ROI a few mm apart along the
barrel), as a kill leaves the run folder."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path
from typing import Any


def captures(run_dir: Path) -> dict[str, dict[str, Any]]:
    """The journal's close-ups by stop id (the capture records, in journal order)."""
    out: dict[str, dict[str, Any]] = {}
    for line in (run_dir / "journal.jsonl").open():
        e = json.loads(line)
        if e["type"] == "capture":
            out[e["event"]["capture"]["stop_id"]] = e["event"]["capture"]
    return out


def crash_between_closeups_from_one_pose(run_dir: Path, dest: Path) -> tuple[str, float]:
    """Copy the finished mission ``run_dir`` to ``dest`` with its journal cut right after the
    first close-up whose next one was taken from the same base pose (every file kept, the
    findings removed). Returns the next close-up's stop id and the x it was taken from."""
    lines = (run_dir / "journal.jsonl").read_bytes().splitlines(keepends=True)
    caps = [
        (i, e["event"]["capture"])
        for i, e in enumerate(json.loads(line) for line in lines)
        if e["type"] == "capture"
    ]
    pairs = itertools.pairwise(caps)
    pair = next(((i, nxt) for (i, cap), (_, nxt) in pairs if cap["x_m"] == nxt["x_m"]), None)
    assert pair is not None, "no two close-ups taken from one pose in this mission"
    i, nxt = pair
    shutil.copytree(run_dir, dest)
    (dest / "findings.json").unlink()
    (dest / "journal.jsonl").write_bytes(b"".join(lines[: i + 1]))
    return str(nxt["stop_id"]), float(nxt["x_m"])
