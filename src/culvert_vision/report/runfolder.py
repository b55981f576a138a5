"""Reading a run folder (``runs/<mission-id>/``) for the report: mission.json, journal.jsonl,
truth.json and findings.json. Tolerant where a run may be incomplete (an interrupted mission,
a journal whose last line was cut by a power loss), strict where the data would be wrong."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Rig
from culvert_vision.report.findings import FindingsFile, load_findings


@dataclass
class RunFolder:
    """The files of one run, decoded. ``notes`` lists what was missing or odd (for the
    report's footer), never silently dropped."""

    path: Path
    findings: FindingsFile
    mission: dict[str, Any] | None = None
    truth: dict[str, Any] | None = None
    journal: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def mission_id(self) -> str:
        return self.findings.mission_id or (self.mission or {}).get("mission_id") or self.path.name

    @property
    def scene(self) -> str | None:
        return (
            self.findings.scene
            or (self.mission or {}).get("scene")
            or (self.truth or {}).get("scene")
        )

    def started(self) -> datetime | None:
        """Start time of the mission: mission.json, else the journal's first wall time."""
        m = self.mission or {}
        for key in ("started", "started_at", "start_time", "created", "t_wall"):
            t = parse_time(m.get(key))
            if t is not None:
                return t
        for e in self.journal:
            t = parse_time(e.get("t_wall"))
            if t is not None:
                return t
        return None

    def resolve(self, rel: str) -> Path | None:
        """A path from findings.json inside the run folder, or None if it leaves the folder."""
        p = (self.path / rel).resolve()
        try:
            p.relative_to(self.path.resolve())
        except ValueError:
            return None
        return p


def parse_time(v: Any) -> datetime | None:
    """ISO 8601 text or POSIX seconds to an aware datetime (UTC when no zone is given)."""
    if v is None or isinstance(v, bool):
        return None
    if isinstance(v, int | float):
        try:
            return datetime.fromtimestamp(float(v), tz=UTC)
        except (OverflowError, OSError, ValueError):
            return None
    if isinstance(v, str):
        try:
            t = datetime.fromisoformat(v.replace("Z", "+00:00"))
        except ValueError:
            return None
        return t if t.tzinfo else t.replace(tzinfo=UTC)
    return None


def read_journal(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """Events of a journal.jsonl and notes on lines that could not be read (a torn last line
    after a crash is expected; a bad line in the middle is reported)."""
    events: list[dict[str, Any]] = []
    notes: list[str] = []
    if not path.is_file():
        return events, [f"{path.name} not found"]
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            where = "last line (torn write?)" if n == len(lines) else f"line {n}"
            notes.append(f"{path.name}: {where} is not JSON; skipped")
            continue
        if isinstance(e, dict):
            events.append(e)
    return events, notes


def _read_json(path: Path, notes: list[str]) -> dict[str, Any] | None:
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


def read_run(run_dir: str | Path) -> RunFolder:
    """Read a run folder; raises FindingsError when findings.json is missing or invalid."""
    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(
            f"{run}: not a folder; pass a run folder such as runs/<mission-id>/"
        )
    findings = load_findings(run)
    notes: list[str] = []
    mission = _read_json(run / "mission.json", notes)
    if mission is None and not (run / "mission.json").is_file():
        notes.append("mission.json not found")
    truth = _read_json(run / "truth.json", notes)
    journal, jnotes = read_journal(run / "journal.jsonl")
    return RunFolder(run, findings, mission, truth, journal, notes + jnotes)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _camera(spec: Any, base: PinholeCamera) -> PinholeCamera:
    if not isinstance(spec, dict):
        return base
    keys = ("width", "height", "fx", "fy", "cx", "cy")
    if not all(isinstance(spec.get(k), int | float) for k in keys):
        return base
    return PinholeCamera(
        int(spec["width"]),
        int(spec["height"]),
        float(spec["fx"]),
        float(spec["fy"]),
        float(spec["cx"]),
        float(spec["cy"]),
    )


def _limits_rad(spec: Any, base: tuple[float, float]) -> tuple[float, float]:
    if isinstance(spec, list | tuple) and len(spec) == 2:
        return (math.radians(float(spec[0])), math.radians(float(spec[1])))
    return base


def rig_of_run(run_dir: str | Path) -> tuple[Rig, str | None]:
    """The rig a run used, from mission.json's ``rig``: a rig config mapping (the YAML's
    layout), the mission's summary (camera intrinsics and gimbal limits in degrees; mounts
    from the default rig), or a rig file path; else the shipped default rig, with a note."""
    from culvert_vision.config.loader import ConfigError, validate
    from culvert_vision.config.rig import RigConfig, load_rig

    m = _read_json(Path(run_dir) / "mission.json", [])
    spec = (m or {}).get("rig")
    default = load_rig()
    if spec is None:
        return default, None
    try:
        if isinstance(spec, str) and Path(spec).is_file():
            return load_rig(spec), None
        if isinstance(spec, dict) and "gimbal" in spec:
            return validate(spec, RigConfig, "mission.json:rig").to_rig(), None
        if isinstance(spec, dict):
            rig = replace(
                default,
                camera1=_camera(spec.get("camera1"), default.camera1),
                camera2=_camera(spec.get("camera2"), default.camera2),
                pan_limits_rad=_limits_rad(spec.get("pan_limits_deg"), default.pan_limits_rad),
                tilt_limits_rad=_limits_rad(spec.get("tilt_limits_deg"), default.tilt_limits_rad),
            )
            if isinstance(spec.get("name"), str):
                rig = replace(rig, name=spec["name"])
            return rig, None
    except (ConfigError, ValueError, TypeError) as exc:
        return (
            default,
            f"mission.json rig not usable ({str(exc).splitlines()[0]}); default rig assumed",
        )
    return default, "mission.json rig not recognised; default rig assumed"


def vlm_times(journal: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """When each VLM call of the mission was asked and answered (mission clock, seconds), from
    the journal: keys ``propose:W03`` and ``assess:W03-R2``. Best effort: events of another
    layout are ignored, so a report never fails on them."""
    out: dict[str, dict[str, float]] = {}

    def slot(key: str) -> dict[str, float]:
        return out.setdefault(key, {})

    for e in journal:
        t = e.get("t_sim_s")
        if not isinstance(t, int | float):
            continue
        typ = e.get("type")
        if typ == "vlm_request" and isinstance(e.get("key"), str):
            parts = e["key"].split(":")
            if len(parts) >= 2 and parts[0] in ("propose", "assess"):
                slot(f"{parts[0]}:{parts[1]}").setdefault("requested_s", float(t))
            continue
        ev = e.get("event")
        body: dict[str, Any] = ev if isinstance(ev, dict) else {}
        rec = body.get(typ) if typ in ("proposal", "assessment") else None
        if not isinstance(rec, dict):
            continue
        if typ == "proposal" and isinstance(rec.get("waypoint"), int):
            key = f"propose:W{rec['waypoint']:02d}"
        elif typ == "assessment" and isinstance(rec.get("roi_id"), str):
            key = f"assess:{rec['roi_id']}"
        else:
            continue
        s = slot(key)
        s["answered_s"] = float(t)
        if isinstance(rec.get("latency_s"), int | float):
            s["latency_s"] = float(rec["latency_s"])
    return out
