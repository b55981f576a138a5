"""``mission.json``: what was flown (config, runner options, the exact rig, versions, VLM
backends, launch options), written once when a mission starts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from culvert_vision.runfolder.atomic import atomic_write_json
from culvert_vision.runfolder.errors import RunFolderError, RunFolderNotFound
from culvert_vision.runfolder.layout import MISSION_JSON, MISSION_SCHEMA


def write_mission(run_dir: Path, doc: dict[str, Any]) -> Path:
    """Write ``mission.json`` atomically, tagged with :data:`MISSION_SCHEMA`."""
    path = Path(run_dir) / MISSION_JSON
    atomic_write_json(path, {"schema": MISSION_SCHEMA, **doc})
    return path


def read_mission(run_dir: Path) -> dict[str, Any]:
    """``mission.json`` of a run folder, strictly: it must exist and be of this format."""
    path = Path(run_dir) / MISSION_JSON
    if not path.exists():
        raise RunFolderNotFound(
            f"{path}: no mission.json; RUN_DIR must be a run folder of culvert-vision inspect"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunFolderError(f"{path}: not readable as JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("schema") != MISSION_SCHEMA:
        got = data.get("schema") if isinstance(data, dict) else type(data).__name__
        raise RunFolderError(f"{path}: schema {got!r} is not {MISSION_SCHEMA!r}")
    return data


def read_json_object(path: Path, notes: list[str]) -> dict[str, Any] | None:
    """A JSON object file, tolerantly: None when absent; None and a note in ``notes`` when it
    is unreadable or not an object (a reader of old or damaged runs goes on)."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        notes.append(f"{path.name}: not readable ({exc}); ignored")
        return None
    if not isinstance(data, dict):
        notes.append(f"{path.name}: not a JSON object; ignored")
        return None
    return data
