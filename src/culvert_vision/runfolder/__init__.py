"""The run folder's format: written by the mission, read by everything else.

One place for each fact of ``runs/<mission-id>/``. The mission (``mission.runner``, the ROS 2
inspection node) writes through it; the report, the evaluation, the history, the replay
backends, ROS 2 and the archive read through it.

Layout and ids (:mod:`~culvert_vision.runfolder.layout`)
    ``MISSION_JSON``, ``JOURNAL``, ``TRUTH_JSON``, ``FINDINGS_JSON``, ``FINDINGS_CSV``,
    ``REPORT_HTML``, ``FRAMES_DIR``, ``CLOSEUPS_DIR``; ``MISSION_SCHEMA``, ``FINDINGS_SCHEMA``,
    ``RIG_SCHEMA``; ``RunLayout(root)`` with ``.mission_json`` ..., ``frame_rel(waypoint,
    part)``, ``closeup_rel(stop_id, part)`` and ``resolve(rel)`` (None outside the folder).
Writing (:mod:`~.atomic`, :mod:`~.images`)
    ``atomic_write_bytes/text/json(path, ...) -> sha256`` (temp name, fsync, rename, fsync of
    the folder), ``write_new`` (an unjournaled orphan is moved to ``orphans/``), ``set_aside``,
    ``sha256_file``, ``sha256_bytes``; ``png_bytes``, ``read_png``, ``depth_png_bytes``,
    ``decode_depth_png``, ``read_depth_png`` (16-bit mm), ``truth_bytes``, ``read_truth``.
The journal (:mod:`~.journal`)
    ``Entry`` (every line's ``type``, one name for writer and readers);
    ``Journal(path, start_seq=0)`` with ``append(type, t_sim_s, **payload)``,
    ``append_event(type, t_sim_s, record)``, ``close()``; ``read_journal(path) ->
    JournalContents`` (``entries``, ``warnings`` for torn lines, ``of_type(type)``,
    ``events(EVENT_TYPES)``, ``last_seq``, ``last_t_sim``; ``RunFolderNotFound`` if absent);
    ``event_field(entry, key)``: a field of a controller event's record in a line.
Records (:mod:`~.codec`)
    ``encode(record) -> JSON-able``, ``decode(type, data) -> record`` (type-hint driven).
``mission.json`` and the rig (:mod:`~.mission`, :mod:`~.rig`)
    ``write_mission(run_dir, doc)``, ``read_mission(run_dir)`` (strict),
    ``read_json_object(path, notes)`` (tolerant); ``rig_to_json(rig)`` /
    ``rig_from_json(data)``: exact (``rig_from_json(rig_to_json(r)) == r``);
    ``rig_from_mission(mission_doc)`` and ``rig_of_run(run_dir) -> (Rig, note | None)``: the
    note is None exactly when the rig is what was flown (older folders still read).
``findings.json`` (:mod:`~.findings`)
    pydantic models ``FindingsFile``, ``Finding``, ``Extent``, ``Closeup``, ``Viewpoint``,
    ``Provenance``, ``Call``, ``Summary``; ``LABELS``, ``POSITIVE_LABELS``;
    ``parse_findings``, ``load_findings``, ``findings_schema()``, ``shipped_schema_path()``;
    ``write_findings(run_dir, doc)`` validates first: an invalid document goes to
    ``findings.invalid.json`` and ``FindingsWriteError`` (a bug, not a user error) names each
    bad key. Reading a bad ``findings.json`` raises ``FindingsError`` (a ``UserError``).
Integrity (:mod:`~.integrity`)
    ``check_run_folder(run_dir, have=None) -> Integrity`` (``problems``: a journal cut
    mid-line, no ``mission_end`` beside ``findings.json``, files that differ from their
    recorded sha256; ``notes``; ``message()``); ``require_intact`` raises
    ``RunFolderDamaged`` (exit 2) naming each problem and the recovery.
The whole folder (:mod:`~.run`)
    ``read_run(run_dir) -> RunFolder`` (``findings``, ``rig``, ``rig_note``, ``mission``,
    ``truth``, ``journal`` entries, ``notes``, ``started()``, ``resolve(rel)``);
    ``parse_time``; ``vlm_times(journal)``.

Errors (:mod:`~.errors`) are user errors (exit code 2): ``RunFolderError`` (a ``ValueError``:
not this format; ``RigRecordError`` and ``FindingsError`` are kinds of it or alike) and
``RunFolderNotFound`` (a ``FileNotFoundError``: no such folder, no ``mission.json``, no journal).

``culvert_vision.runfolder`` imports ``geometry``, ``config``, ``core`` and ``errors`` only.
"""

from culvert_vision.runfolder.atomic import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    json_bytes,
    set_aside,
    sha256_bytes,
    sha256_file,
    write_new,
)
from culvert_vision.runfolder.codec import decode, encode
from culvert_vision.runfolder.errors import RunFolderError, RunFolderNotFound
from culvert_vision.runfolder.findings import (
    LABELS,
    POSITIVE_LABELS,
    Finding,
    FindingsError,
    FindingsFile,
    FindingsWriteError,
    findings_schema,
    load_findings,
    parse_findings,
    write_findings,
)
from culvert_vision.runfolder.images import (
    decode_depth_png,
    depth_png_bytes,
    png_bytes,
    read_depth_png,
    read_png,
    read_truth,
    truth_bytes,
)
from culvert_vision.runfolder.integrity import (
    Integrity,
    RunFolderDamaged,
    check_run_folder,
    require_intact,
)
from culvert_vision.runfolder.journal import (
    Entry,
    Journal,
    JournalContents,
    event_field,
    read_journal,
)
from culvert_vision.runfolder.layout import (
    CLOSEUPS_DIR,
    FINDINGS_CSV,
    FINDINGS_INVALID_JSON,
    FINDINGS_JSON,
    FINDINGS_SCHEMA,
    FRAMES_DIR,
    JOURNAL,
    MANUAL_DIR,
    MISSION_JSON,
    MISSION_SCHEMA,
    REPORT_HTML,
    RIG_SCHEMA,
    TRUTH_JSON,
    RunLayout,
)
from culvert_vision.runfolder.mission import (
    read_json_object,
    read_mission,
    write_mission,
)
from culvert_vision.runfolder.rig import (
    RigRecordError,
    rig_from_json,
    rig_from_mission,
    rig_of_run,
    rig_to_json,
)
from culvert_vision.runfolder.run import RunFolder, parse_time, read_run, vlm_times

__all__ = [
    "CLOSEUPS_DIR",
    "FINDINGS_CSV",
    "FINDINGS_INVALID_JSON",
    "FINDINGS_JSON",
    "FINDINGS_SCHEMA",
    "FRAMES_DIR",
    "JOURNAL",
    "LABELS",
    "MANUAL_DIR",
    "MISSION_JSON",
    "MISSION_SCHEMA",
    "POSITIVE_LABELS",
    "REPORT_HTML",
    "RIG_SCHEMA",
    "TRUTH_JSON",
    "Entry",
    "Finding",
    "FindingsError",
    "FindingsFile",
    "FindingsWriteError",
    "Integrity",
    "Journal",
    "JournalContents",
    "RigRecordError",
    "RunFolder",
    "RunFolderDamaged",
    "RunFolderError",
    "RunFolderNotFound",
    "RunLayout",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_run_folder",
    "decode",
    "decode_depth_png",
    "depth_png_bytes",
    "encode",
    "event_field",
    "findings_schema",
    "json_bytes",
    "load_findings",
    "parse_findings",
    "parse_time",
    "png_bytes",
    "read_depth_png",
    "read_journal",
    "read_json_object",
    "read_mission",
    "read_png",
    "read_run",
    "read_truth",
    "require_intact",
    "rig_from_json",
    "rig_from_mission",
    "rig_of_run",
    "rig_to_json",
    "set_aside",
    "sha256_bytes",
    "sha256_file",
    "truth_bytes",
    "vlm_times",
    "write_findings",
    "write_mission",
    "write_new",
]
