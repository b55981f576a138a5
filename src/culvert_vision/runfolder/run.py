"""Reading a whole run folder for the report, the history and the archive: ``findings.json``
(strict: it must follow its contract), ``mission.json``, ``truth.json``, ``journal.jsonl`` and
the exact rig. Tolerant where a run may be incomplete (an interrupted mission, a journal whose
last line was cut by a power loss): what is missing or odd is listed in ``notes``."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from culvert_vision.geometry.rig import Rig
from culvert_vision.runfolder.errors import RunFolderNotFound
from culvert_vision.runfolder.findings import FindingsFile, load_findings
from culvert_vision.runfolder.journal import Entry, event_field, read_journal
from culvert_vision.runfolder.layout import JOURNAL, MISSION_JSON, TRUTH_JSON, RunLayout
from culvert_vision.runfolder.mission import read_json_object
from culvert_vision.runfolder.rig import rig_from_mission


@dataclass
class RunFolder:
    """The files of one run, decoded. ``notes`` lists what was missing or odd (for the
    report's footer), never silently dropped."""

    path: Path
    findings: FindingsFile
    rig: Rig
    mission: dict[str, Any] | None = None
    truth: dict[str, Any] | None = None
    journal: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: None when ``rig`` is exactly what was flown; else why it is not (default assumed, ...).
    rig_note: str | None = None

    @property
    def layout(self) -> RunLayout:
        return RunLayout(self.path)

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
        return self.layout.resolve(rel)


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


def read_run(run_dir: str | Path) -> RunFolder:
    """Read a run folder; raises FindingsError when findings.json is missing or invalid.
    Old run folders (an older rig summary, no rig at all) read with ``rig_note`` saying what
    was assumed."""
    run = Path(run_dir)
    if not run.is_dir():
        raise RunFolderNotFound(
            f"{run}: not a folder; pass a run folder such as runs/<mission-id>/"
        )
    findings = load_findings(run)
    notes: list[str] = []
    mission = read_json_object(run / MISSION_JSON, notes)
    if mission is None and not (run / MISSION_JSON).is_file():
        notes.append(f"{MISSION_JSON} not found")
    rig, rig_note = rig_from_mission(mission)
    truth = read_json_object(run / TRUTH_JSON, notes)
    journal: list[dict[str, Any]] = []
    try:
        contents = read_journal(run / JOURNAL)
        journal, notes = contents.entries, notes + contents.warnings
    except FileNotFoundError:
        notes.append(f"{JOURNAL} not found")
    return RunFolder(run, findings, rig, mission, truth, journal, notes, rig_note)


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
        if typ == Entry.VLM_REQUEST and isinstance(e.get("key"), str):
            parts = e["key"].split(":")
            if len(parts) >= 2 and parts[0] in ("propose", "assess"):
                slot(f"{parts[0]}:{parts[1]}").setdefault("requested_s", float(t))
            continue
        rec = event_field(e, typ) if typ in (Entry.PROPOSAL, Entry.ASSESSMENT) else None
        if not isinstance(rec, dict):
            continue
        if typ == Entry.PROPOSAL and isinstance(rec.get("waypoint"), int):
            key = f"propose:W{rec['waypoint']:02d}"
        elif typ == Entry.ASSESSMENT and isinstance(rec.get("roi_id"), str):
            key = f"assess:{rec['roi_id']}"
        else:
            continue
        s = slot(key)
        s["answered_s"] = float(t)
        if isinstance(rec.get("latency_s"), int | float):
            s["latency_s"] = float(rec["latency_s"])
    return out
