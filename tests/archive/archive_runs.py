"""Repeat inspections of culvert-110 as synthetic run folders (report/testing.py's writer, at
1/4 camera resolution), edited the way a later inspection differs: odometry shifted by a few
decimetres with centimetre jitter, one defect grown, one repaired (gone where the later run
imaged it), one new.

The base run (seed 3, 8 defects over 66 m) has its findings at x = 2.2, 12.2, 19.8, 32.0,
35.7, 48.2, 50.4, 64.9 m; every one is inside an answered camera-1 frame (frames every 5 m),
so a defect missing from a later run is 'resolved', not 'not revisited'.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from synthetic_runs import grow, shift_finding, write_synthetic_run

SCENE = "culvert-110"
GROWN, RESOLVED = 1, 3
OFFSETS_M = (0.0, 0.4, 0.25)
NEW_X_M = (None, 27.0, 42.0)  # reference x of the defect each later inspection finds new
Edit = Callable[[dict[str, Any], list[dict[str, Any]]], None]


def base_run(root: Path) -> Path:
    return write_synthetic_run(
        root / "base", seed=3, n_defects=8, length_m=66.0,
        frame_size=(320, 180), closeup_size=(612, 512),
    )  # fmt: skip


def copy_run(src: Path, dst: Path, edit: Edit, days: int) -> Path:
    """A copy of ``src`` under a new mission id, of scene culvert-110, started ``days``
    later, with its findings and journal changed by ``edit``."""
    shutil.copytree(src, dst)
    doc = json.loads((dst / "findings.json").read_text())
    events = [json.loads(line) for line in (dst / "journal.jsonl").read_text().splitlines()]
    edit(doc, events)
    doc["mission_id"], doc["scene"] = dst.name, SCENE
    (dst / "findings.json").write_text(json.dumps(doc))
    (dst / "journal.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
    mission = json.loads((dst / "mission.json").read_text())
    mission["mission_id"], mission["scene"] = dst.name, SCENE
    t0 = datetime.fromisoformat(mission["started"])
    mission["started"] = (t0 + timedelta(days=days)).isoformat()
    (dst / "mission.json").write_text(json.dumps(mission))
    truth = json.loads((dst / "truth.json").read_text())
    truth["scene"] = SCENE
    (dst / "truth.json").write_text(json.dumps(truth))
    return dst


def _new_finding(template: dict[str, Any], fid: str, x_m: float) -> dict[str, Any]:
    new = json.loads(json.dumps(template))
    new["id"], new["closeups"] = fid, []
    shift_finding(new, x_m - new["x_m"])
    new["clock"], new["clock_label"] = 3.0, "3 o'clock"
    new["extent"]["angle_start_rad"] = math.pi / 2 - 0.2
    new["extent"]["angle_end_rad"] = math.pi / 2 + 0.2
    return new


def later_edit(k: int, ids: list[str], seed: int) -> Edit:
    """Inspection k (1, 2) of the series: all earlier new defects kept, GROWN grown again,
    RESOLVED gone, a new one at NEW_X_M[k], odometry offset OFFSETS_M[k]."""

    def edit(doc: dict[str, Any], events: list[dict[str, Any]]) -> None:
        rng = np.random.default_rng(seed)
        off = OFFSETS_M[k]
        keep = []
        for f in sorted(doc["findings"], key=lambda f: f["x_m"]):
            i = ids.index(f["id"])
            if i == RESOLVED:
                continue
            shift_finding(f, off + float(rng.normal(0.0, 0.01)))
            if i == GROWN:
                grow(f, 1.6**k, 1.4**k)
            keep.append(f)
        for j in range(1, k + 1):
            keep.append(_new_finding(keep[0], f"W09-R{8 + j}", float(NEW_X_M[j] or 0.0) + off))
        doc["findings"] = keep
        for e in events:
            if e["type"] == "observation":
                e["event"]["frame"]["x_m"] += off

    return edit


def culvert_110_series(root: Path, n: int = 2) -> tuple[list[Path], list[str]]:
    """``n`` (2 or 3) inspections of culvert-110 a year apart and the base finding ids in x
    order."""
    base = base_run(root)
    doc = json.loads((base / "findings.json").read_text())
    ids = [f["id"] for f in sorted(doc["findings"], key=lambda f: f["x_m"])]
    runs = [copy_run(base, root / "culvert-110-2025", lambda d, e: None, days=0)]
    for k in range(1, n):
        runs.append(
            copy_run(base, root / f"culvert-110-{2025 + k}", later_edit(k, ids, 7 + k), 365 * k)
        )
    return runs, ids
