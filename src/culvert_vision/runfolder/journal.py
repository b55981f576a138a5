"""``journal.jsonl``: the append-only, fsync'd record of a mission, and reading it back.

One JSON event a line, each with ``seq``, ``type``, ``t_sim_s`` and ``t_wall``. Controller
events carry ``event`` (the record, encoded) and ``event_type`` (its class name) so that
:meth:`JournalContents.events` can decode them again. A line cut short by a kill is detected on
reading (it does not parse) and skipped with a warning; the writer then starts on a fresh line,
so the file stays append-only.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from culvert_vision.runfolder.codec import decode, encode
from culvert_vision.runfolder.errors import RunFolderNotFound


class Entry(StrEnum):
    """The ``type`` of a journal line: one name for the writer and every reader. Controller
    events (with ``event_type`` and ``event``) are START ... FAULT; the rest are the runner's
    own notes. A reader must skip types it does not know (a newer writer may add some)."""

    MISSION_START = "mission_start"  # mission id, config, VLM backends, waypoints
    RESUME = "resume"  # a new process took over: warnings, where the robot was
    PREFLIGHT = "preflight"  # the checks before the robot moved
    START = "start"
    RESUMED = "resumed"
    OBSERVATION = "observation"  # a camera-1 frame (FrameCaptured)
    VLM_REQUEST = "vlm_request"  # a proposer or assessor was asked (key, role, backend)
    PROPOSAL = "proposal"  # its answer (ProposalReady)
    FUSION = "fusion"  # culvert fit and ROIs placed on the wall (Analysed)
    PLAN = "plan"  # viewpoints and stops (Planned)
    CAPTURE = "capture"  # a camera-2 close-up (StopVisited)
    ASSESSMENT = "assessment"  # (AssessmentReady)
    FAULT = "fault"  # a hardware fault or an interrupt (HardwareFaulted)
    SAFE_STATE = "safe_state"
    BATTERY_LOW = "battery_low"  # below the return threshold (BatteryLow)
    RETURNED = "returned"  # back at the entrance portal (ReturnedToPortal)
    EXITED = "exited"  # out at the exit portal, the robot's work done (LeftCulvert)
    VLM_BACKOFF = "vlm_backoff"  # a rate-limited call, asked again after a backoff
    FINDINGS = "findings"  # findings.json written (FindingsWritten)
    REGISTRATION = "registration"  # a revisit's odometry against the earlier run (Registered)
    KNOWN_CHECK = "known_check"  # a known defect's close-up against the earlier one
    MISSION_END = "mission_end"
    TEARDOWN = "teardown"  # release steps that failed at disconnect (a lease not returned)


@dataclass(frozen=True)
class JournalContents:
    """The whole lines of a journal (``entries``, in file order) and what was skipped."""

    entries: list[dict[str, Any]]
    warnings: list[str]

    def events(self, types: Mapping[str, type]) -> list[Any]:
        """The controller events, decoded with ``types`` (event class name -> class; the
        mission's ``EVENT_TYPES``), in journal order."""
        return [
            decode(types[e["event_type"]], e.get("event", {}))
            for e in self.entries
            if "event_type" in e
        ]

    def of_type(self, type_: str) -> list[dict[str, Any]]:
        return [e for e in self.entries if e.get("type") == type_]

    @property
    def last_seq(self) -> int:
        return max((int(e.get("seq", 0)) for e in self.entries), default=0)

    @property
    def last_t_sim(self) -> float:
        return max((float(e.get("t_sim_s") or 0.0) for e in self.entries), default=0.0)


def event_field(entry: dict[str, Any], key: str) -> Any:
    """The field ``key`` of a controller event's record in a journal line (``frame`` of an
    observation, ``proposal`` of a proposal, ``rois`` of a fusion), or None."""
    ev = entry.get("event")
    return ev.get(key) if isinstance(ev, dict) else None


def read_journal(path: Path) -> JournalContents:
    """All whole lines of a journal; torn or garbled lines are skipped with a warning (a torn
    last line after a kill is expected; one in the middle is reported as such)."""
    if not path.exists():
        raise RunFolderNotFound(
            f"{path}: no journal here; is this a run folder of culvert-vision inspect?"
        )
    entries: list[dict[str, Any]] = []
    warnings: list[str] = []
    lines = path.read_bytes().split(b"\n")
    while lines and not lines[-1].strip():
        lines.pop()
    for i, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
            if not isinstance(obj, dict) or "type" not in obj:
                raise ValueError("not a journal event")
        except (ValueError, UnicodeDecodeError):
            where = "at the end" if i == len(lines) else f"on line {i}"
            warnings.append(
                f"{path.name}: dropped a partial or garbled line {where} "
                f"({len(raw)} bytes; a kill mid-write)"
            )
            continue
        entries.append(obj)
    return JournalContents(entries, warnings)


class Journal:
    """Append-only, fsync'd JSON-lines writer. One process writes a journal at a time.

    Life cycle: construct (opens for appending) -> :meth:`append` ... -> :meth:`close`."""

    def __init__(self, path: Path, *, start_seq: int = 0) -> None:
        self.path = path
        self._seq = start_seq
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(path, "ab")  # noqa: SIM115 - held open for the mission's life
        # A kill mid-write leaves a line without its newline: start on a fresh line.
        if self._fh.tell() > 0:
            with open(path, "rb") as r:
                r.seek(-1, os.SEEK_END)
                if r.read(1) != b"\n":
                    self._fh.write(b"\n")
                    self._fh.flush()

    @property
    def seq(self) -> int:
        return self._seq

    def append(self, type_: str, t_sim_s: float, **payload: Any) -> int:
        self._seq += 1
        entry = {
            "seq": self._seq,
            "type": type_,
            "t_sim_s": round(float(t_sim_s), 6),
            "t_wall": time.time(),
        }
        entry.update(payload)
        line = json.dumps(encode(entry), separators=(",", ":"), allow_nan=False) + "\n"
        self._fh.write(line.encode())
        self._fh.flush()
        os.fsync(self._fh.fileno())
        return self._seq

    def append_event(self, type_: str, t_sim_s: float, event: Any, **extra: Any) -> int:
        """Journal a controller event (a record) so :meth:`JournalContents.events` decodes it."""
        return self.append(
            type_, t_sim_s, event_type=type(event).__name__, event=encode(event), **extra
        )

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
