"""Is a run folder whole? Checked before anything permanent (``archive import``, ``push``) or
derived (``report``, ``evaluate``, ``history``, ``export``) is made of it.

A run folder is damaged when

* its journal ends mid-line (a copy cut short, a disk that filled; a line torn by a kill that a
  later ``resume`` entry follows is the mission's own recovery, not damage),
* its journal has no ``mission_end`` while ``findings.json`` exists (events lost at the end:
  the findings were written, the record of the mission that made them is short),
* a file differs from the sha256 the mission recorded for it (journal frames and captures,
  findings' close-ups).

A recorded file that is missing is noted, not damage (the importer lists it). The archive and
the push refuse a damaged folder (:func:`require_intact`); the report and the others warn.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from culvert_vision.runfolder.atomic import sha256_file
from culvert_vision.runfolder.errors import RunFolderError
from culvert_vision.runfolder.journal import Entry
from culvert_vision.runfolder.layout import FINDINGS_JSON, JOURNAL, RunLayout

#: What to do about a damaged folder, said with every refusal and warning.
RECOVER = (
    "recover with `culvert-vision inspect --resume RUN_DIR` (the robot's own copy), or copy "
    "the run folder again from the robot"
)


class RunFolderDamaged(RunFolderError):
    """A run folder failed its integrity check; the message names each problem and the fix."""


@dataclass
class Integrity:
    """The outcome of :func:`check_run_folder`: ``problems`` (damage, one line each) and
    ``notes`` (odd but not damage: recorded files that are missing)."""

    root: Path
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def message(self) -> str:
        """One line: the folder, each problem, the fix."""
        return f"{self.root}: damaged run folder: {'; '.join(self.problems)}; {RECOVER}"


def _few(items: list[str], n: int = 3) -> str:
    more = f" and {len(items) - n} more" if len(items) > n else ""
    return ", ".join(items[:n]) + more


def records_under(obj: Any, key: str, depth: int = 0) -> Iterator[dict[str, Any]]:
    """Dicts under ``key`` anywhere (a few levels deep) in a journal event (the frame record
    of an observation, the captures of a plan's stop ...), for readers of any journal age."""
    if depth > 4 or not isinstance(obj, dict):
        return
    v = obj.get(key)
    if isinstance(v, dict):
        yield v
    for w in obj.values():
        if isinstance(w, dict):
            yield from records_under(w, key, depth + 1)


def recorded_hashes(
    journal: list[dict[str, Any]], findings_doc: Mapping[str, Any] | None
) -> dict[str, str]:
    """sha256 per relative path as the mission recorded it: journal frames and captures (and
    their depth images), then the close-ups of ``findings.json`` (a parsed document)."""
    out: dict[str, str] = {}
    for e in journal:
        for key in ("frame", "capture"):
            for r in records_under(e, key):
                for pk, sk in (("path", "sha256"), ("depth_path", "depth_sha256")):
                    p, s = r.get(pk), r.get(sk)
                    if isinstance(p, str) and isinstance(s, str):
                        out[p] = s
    for f in (findings_doc or {}).get("findings") or []:
        for c in (f.get("closeups") or []) if isinstance(f, dict) else []:
            if isinstance(c, dict) and isinstance(c.get("path"), str) and c.get("sha256"):
                out.setdefault(c["path"], str(c["sha256"]))
    return out


def _journal_lines(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The journal's whole entries and its problems (an end mid-line; a garbled line that no
    ``resume`` follows)."""
    data = path.read_bytes()
    lines = data.split(b"\n")
    entries: list[dict[str, Any]] = []
    bad: list[int] = []
    for i, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            bad.append(i)
            continue
        if isinstance(obj, dict) and "type" in obj:
            entries.append(obj)
        else:
            bad.append(i)
    problems = []
    last = len(lines) - 1 if data.endswith(b"\n") else len(lines)
    if (data.strip() and not data.endswith(b"\n")) or (bad and bad[-1] >= last):
        problems.append(
            f"{JOURNAL} ends mid-line after {len(entries)} whole events (the file was cut short)"
        )
    mid = [i for i in bad if i < last]
    # A line torn by a kill is followed by the resumed process's ``resume`` entry.
    if mid and not any(e.get("type") == Entry.RESUME for e in entries):
        problems.append(f"{JOURNAL} has garbled lines ({_few([str(i) for i in mid])})")
    return entries, problems


def check_run_folder(run_dir: str | Path, have: Mapping[str, str] | None = None) -> Integrity:
    """The integrity of a run folder (module docstring). ``have``: the sha256 of its files by
    relative path where the caller hashed them already (the importer's scan); else each
    recorded file is hashed here."""
    root = Path(run_dir)
    lay = RunLayout(root)
    out = Integrity(root)
    if not lay.journal.is_file():
        return out  # not a run folder: the readers say so, with their own message
    entries, out.problems = _journal_lines(lay.journal)
    findings_doc: dict[str, Any] | None = None
    if lay.findings_json.is_file():
        try:
            doc = json.loads(lay.findings_json.read_text(encoding="utf-8"))
            findings_doc = doc if isinstance(doc, dict) else None
        except (OSError, UnicodeDecodeError, ValueError):
            findings_doc = None  # the findings reader names a bad findings.json
        if not any(e.get("type") == Entry.MISSION_END for e in entries):
            out.problems.append(
                f"{JOURNAL} has no mission_end although {FINDINGS_JSON} exists (events lost "
                "at its end)"
            )
    bad, missing = [], []
    for rel, sha in sorted(recorded_hashes(entries, findings_doc).items()):
        p = lay.resolve(rel)
        if have is not None:
            got = have.get(rel)
        else:
            got = sha256_file(p) if p is not None and p.is_file() else None
        if got is None:
            missing.append(rel)
        elif got != sha:
            bad.append(rel)
    if bad:
        out.problems.append(
            f"{len(bad)} file(s) differ from the sha256 the mission recorded ({_few(bad)})"
        )
    if missing:
        out.notes.append(f"recorded but missing from the run folder: {_few(missing, 5)}")
    return out


def require_intact(run_dir: str | Path, have: Mapping[str, str] | None = None) -> Integrity:
    """:func:`check_run_folder`, raising :class:`RunFolderDamaged` (exit code 2) when damaged."""
    res = check_run_folder(run_dir, have)
    if not res.ok:
        raise RunFolderDamaged(res.message())
    return res
