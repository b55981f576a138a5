"""Importing a run folder as an inspection of a registered culvert.

1. **Scan**: every file of the run folder with its sha256 (derived outputs that ``report``
   rewrites, and ``orphans/`` of killed attempts, aside); files whose sha256 the mission
   recorded (frames, close-ups) must still match it.
2. **Idempotent**: the run's mission id names the inspection. The same files again: the
   existing inspection, nothing written. Any file changed, added or removed since: refused
   with the list, never merged (an inspection is immutable once imported).
3. **Store**: contents not yet in the store are encoded (lossless, see :mod:`.store`) in a
   thread pool and written, before the first database statement (the transaction, which on
   SQLite holds the write lock, stays short). A changed run or a run of another culvert is
   refused before anything is written; an import that fails after writing removes the
   contents it added that no committed row lists (``archive gc`` sweeps what a crash left).
   Under the store lock (:func:`lock_store`, shared; ``gc`` takes it alone) every content the
   inspection lists is made sure to be in the store, so ``gc`` running at the same time
   never removes a blob a committed inspection lists. Then rows for
   the inspection, its files, frames, close-ups and findings are added and the culvert's
   defect tracks stepped by this inspection (:mod:`.tracks`), all in one transaction.

Run folders are read with the report's reader (``culvert_vision.runfolder``, ``history_io.py``):
findings, journal (frames and captures with their poses), rig, culvert circle.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from culvert_vision.archive import models as m
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.store import BlobStore, Encoded, content_problem, encode_file
from culvert_vision.archive.tracks import camera_json, update_tracks
from culvert_vision.report.history import HistoryConfig, View
from culvert_vision.report.history_io import run_circle, run_views
from culvert_vision.report.review import scene_of
from culvert_vision.runfolder import RunFolder, integrity, read_run, sha256_bytes, sha256_file
from culvert_vision.runfolder.findings import FindingsError
from culvert_vision.runfolder.layout import DERIVED_FILES

#: Folders that are not part of the record: files of killed attempts the journal never named.
IGNORED_DIRS = frozenset({"orphans"})


@dataclass(frozen=True)
class FileEntry:
    path: str
    sha256: str
    size_bytes: int


@dataclass
class RunScan:
    """A run folder's files as the archive keeps them."""

    root: Path
    files: list[FileEntry]
    skipped: list[str] = field(default_factory=list)

    @property
    def manifest_sha256(self) -> str:
        """The identity of the run's content (:func:`manifest_sha256`)."""
        return manifest_sha256((f.path, f.sha256) for f in self.files)

    @property
    def run_bytes(self) -> int:
        return sum(f.size_bytes for f in self.files)

    def by_path(self) -> dict[str, FileEntry]:
        return {f.path: f for f in self.files}


@dataclass
class ImportResult:
    inspection: m.Inspection
    created: bool
    notes: list[str]
    run_bytes: int
    store_bytes_added: int


@contextmanager
def read_committed(session: Session) -> Iterator[Session | None]:
    """A session on a connection of its own that sees only committed rows (on SQLite a
    deferred transaction: it takes no write lock); None when the caller bound a connection."""
    bind = session.get_bind()
    if not isinstance(bind, Engine):
        yield None
        return
    with (
        bind.connect().execution_options(sqlite_begin="DEFERRED") as conn,
        Session(bind=conn) as s,
    ):
        yield s


#: the PostgreSQL advisory lock of the store (imports share it, ``gc`` removes files alone)
STORE_LOCK = 0x43565354  # "CVST"


def lock_store(session: Session, *, exclusive: bool) -> None:
    """Take the store lock until the transaction ends: shared by imports (each makes sure the
    contents it lists are in the store), exclusive for ``gc``'s removals. On PostgreSQL an
    advisory transaction lock (across processes and hosts sharing the database); SQLite's
    write transactions are one at a time already."""
    if session.get_bind().dialect.name != "postgresql":
        return
    fn = "pg_advisory_xact_lock" if exclusive else "pg_advisory_xact_lock_shared"
    session.execute(select(getattr(func, fn)(STORE_LOCK)))


def ensure_stored(store: BlobStore, scan: RunScan) -> None:
    """Every content of the run in the store (one ``gc`` removed before this import took the
    store lock is written again); under :func:`lock_store`."""
    seen: set[str] = set()
    for f in scan.files:
        if f.sha256 not in seen and store.find(f.sha256) is None:
            store.put(_encode(scan, f))
        seen.add(f.sha256)


def repair_blobs(session: Session, store: BlobStore, scan: RunScan) -> int:
    """The listed blobs of an imported run that are missing or damaged in the store written
    again from the run folder (verified against their rows first); how many."""
    fixed = 0
    seen: set[str] = set()
    for f in scan.files:
        row = session.get(m.Blob, f.sha256) if f.sha256 not in seen else None
        seen.add(f.sha256)
        if row is None or store.problem(row) is None:
            continue
        enc = _encode(scan, f)
        if enc.stored_path == row.stored_path and content_problem(enc.data, row) is None:
            store.put(enc, replace=True)
            fixed += 1
    return fixed


def discard_unlisted(
    session: Session, store: BlobStore, written: dict[str, tuple[str, tuple[int, int]]]
) -> int:
    """After a failed import: remove the blobs it wrote that no committed row lists and no
    other import has written again since (their file mark is unchanged). Returns how many."""
    if not written:
        return 0
    with read_committed(session) as s:
        if s is None:
            return 0  # cannot tell what is committed: `archive gc` sweeps them later
        listed = set(s.scalars(select(m.Blob.sha256).where(m.Blob.sha256.in_(list(written)))))
    return store.discard({path: mark for sha, (path, mark) in written.items() if sha not in listed})


def manifest_sha256(files: Iterable[tuple[str, str]]) -> str:
    """The identity of a run's content: sha256 over its (path, sha256) lines sorted by path.
    The inspection's key in the archive and the id of a push of the same run."""
    h = hashlib.sha256()
    for path, sha in sorted(files):
        h.update(f"{path}\t{sha}\n".encode())
    return h.hexdigest()


def scan_run(run_dir: str | Path) -> RunScan:
    """Every file of a run folder with its sha256 (see the module docstring)."""
    root = Path(run_dir)
    if not root.is_dir():
        raise ArchiveError(f"{root}: not a folder; pass a run folder such as runs/<mission-id>/")
    files: list[FileEntry] = []
    skipped: list[str] = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        d = Path(dirpath)
        for name in list(dirnames):
            if (d / name).is_symlink():
                raise ArchiveError(
                    f"{d / name} is a symbolic link: archive a run folder of plain files"
                )
            if d == root and name in IGNORED_DIRS:
                dirnames.remove(name)
                skipped.append(name + "/")
        for name in filenames:
            p = d / name
            rel = p.relative_to(root).as_posix()
            if p.is_symlink() or not p.is_file():
                raise ArchiveError(f"{p} is not a plain file: archive a run folder of plain files")
            if rel in DERIVED_FILES or name.startswith(".tmp"):
                skipped.append(rel)
                continue
            files.append(FileEntry(rel, sha256_file(p), p.stat().st_size))
    files.sort(key=lambda f: f.path)
    return RunScan(root, files, sorted(skipped))


def recorded_hashes(run: RunFolder) -> dict[str, str]:
    """sha256 per file as the mission recorded it (journal frames and captures, findings'
    close-ups)."""
    return integrity.recorded_hashes(run.journal, run.findings.to_json())


def verify_recorded(scan: RunScan) -> list[str]:
    """Refuse a damaged run folder (a journal cut short or ending without its mission_end, a
    file that differs from the sha256 the mission recorded: ``runfolder.integrity``); notes on
    recorded files that are missing."""
    res = integrity.check_run_folder(scan.root, {f.path: f.sha256 for f in scan.files})
    if not res.ok:
        raise ArchiveError(f"cannot import: {res.message()}")
    return res.notes


def _few(items: Iterable[str], n: int = 5) -> str:
    items = list(items)
    more = f" and {len(items) - n} more" if len(items) > n else ""
    return ", ".join(items[:n]) + more


def _refuse_changed(insp: m.Inspection, scan: RunScan) -> ArchiveError:
    old = {f.path: f.sha256 for f in insp.files}
    new = {f.path: f.sha256 for f in scan.files}
    changed = sorted(p for p in old.keys() & new.keys() if old[p] != new[p])
    added = sorted(new.keys() - old.keys())
    removed = sorted(old.keys() - new.keys())
    parts = [
        f"{label}: {_few(ps)}"
        for label, ps in (("changed", changed), ("added", added), ("removed", removed))
        if ps
    ]
    return ArchiveError(
        f"{scan.root}: mission {insp.mission_id} was imported on "
        f"{insp.imported_at:%Y-%m-%d %H:%M} UTC as inspection {insp.id} of {insp.culvert_id}, "
        f"and its files differ now ({'; '.join(parts)}). An imported inspection is immutable: "
        "restore the original files, or give a new mission its own mission id"
    )


def _blob_row(enc: Encoded) -> dict[str, Any]:
    return {
        "sha256": enc.sha256,
        "stored_path": enc.stored_path,
        "encoding": enc.encoding,
        "media_type": enc.media_type,
        "size_bytes": enc.size_bytes,
        "stored_bytes": len(enc.data),
        "width": enc.width,
        "height": enc.height,
        "pixels_sha256": enc.pixels_sha256,
    }


def _encode(scan: RunScan, f: FileEntry) -> Encoded:
    data = (scan.root / f.path).read_bytes()
    if sha256_bytes(data) != f.sha256:
        raise ArchiveError(f"{scan.root / f.path} changed while it was being imported")
    return encode_file(data, f.path, f.sha256)


def store_new_contents(
    store: BlobStore,
    scan: RunScan,
    workers: int | None = None,
    written: dict[str, tuple[str, tuple[int, int]]] | None = None,
) -> tuple[dict[str, dict[str, Any]], int]:
    """Encode and write the run's contents the store does not hold yet, before any database
    work (so the database is not locked while images are encoded). Returns their Blob rows'
    fields by sha256, and the bytes written; ``written`` collects each new blob's stored path
    and file mark as it is written (also when a later one fails), for :func:`discard_unlisted`."""
    todo: dict[str, FileEntry] = {}
    for f in scan.files:
        if f.sha256 not in todo and store.find(f.sha256) is None:
            todo[f.sha256] = f
    rows: dict[str, dict[str, Any]] = {}
    added = 0
    n = workers or min(4, os.cpu_count() or 1)
    # Pillow's encoders release the GIL, so threads use the cores without copying images.
    with ThreadPoolExecutor(max_workers=n) as pool:
        for enc in pool.map(lambda f: _encode(scan, f), todo.values()):
            n_put = store.put(enc)
            if n_put and written is not None:
                written[enc.sha256] = (enc.stored_path, store.mark(enc.stored_path))
            added += n_put
            rows[enc.sha256] = _blob_row(enc)
    return rows, added


def refuse_before_storing(session: Session, scan: RunScan, run: RunFolder, culvert_id: str) -> None:
    """The refusals that need no store, checked against what is committed before a byte is
    written: a changed run, a run already imported for another culvert, a culvert of another
    scene. (The transaction checks all again; an unknown culvert may be the caller's own
    uncommitted one, so it is refused there.)"""
    with read_committed(session) as s:
        if s is None:
            return
        existing = s.scalars(
            select(m.Inspection).where(m.Inspection.mission_id == run.mission_id)
        ).one_or_none()
        if existing is not None:
            _check_existing(existing, scan, culvert_id)
        culvert = s.get(m.Culvert, culvert_id)
        if culvert is not None:
            _check_scene(culvert, culvert_id, run)


def _add_blob_rows(
    session: Session, store: BlobStore, scan: RunScan, rows: dict[str, dict[str, Any]]
) -> None:
    """Blob rows for the run's contents the database does not list yet (a content already in
    the store but not listed, left by an import that failed later, is described again).
    Inserted with ON CONFLICT DO NOTHING: two imports sharing a content at the same time both
    succeed."""
    shas = {f.sha256 for f in scan.files}
    known = set(session.scalars(select(m.Blob.sha256).where(m.Blob.sha256.in_(shas))))
    new: list[dict[str, Any]] = []
    for f in scan.files:
        if f.sha256 in known:
            continue
        row = rows.get(f.sha256)
        if row is None:
            enc = _encode(scan, f)
            store.put(enc)
            row = _blob_row(enc)
        new.append({**row, "created_at": m.utcnow()})
        known.add(f.sha256)
    if not new:
        return
    dialect = session.get_bind().dialect.name
    if dialect == "postgresql":
        from sqlalchemy.dialects.postgresql import insert as pg_insert

        session.execute(pg_insert(m.Blob).on_conflict_do_nothing(index_elements=["sha256"]), new)
    else:
        from sqlalchemy.dialects.sqlite import insert as sqlite_insert

        session.execute(
            sqlite_insert(m.Blob).on_conflict_do_nothing(index_elements=["sha256"]), new
        )


def _matrix(T: Any) -> list[list[float]]:
    return [[float(v) for v in row] for row in T]


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _images(
    run: RunFolder, views: list[View], have: dict[str, str | None]
) -> tuple[list[m.Frame], list[m.Closeup]]:
    """Frame and Closeup rows (without inspection) from the journal and findings; ``have``:
    the image files present, with their sha256 in the store (None: not stored)."""
    pose = {v.path: v for v in views}
    frames: dict[str, m.Frame] = {}
    closeups: dict[str, m.Closeup] = {}
    for e in run.journal:
        for r in integrity.records_under(e, "frame"):
            p = r.get("path")
            if not isinstance(p, str) or p in frames:
                continue
            v = pose.get(p)
            frames[p] = m.Frame(
                path=p,
                sha256=have.get(p),
                waypoint=r.get("waypoint") if isinstance(r.get("waypoint"), int) else None,
                x_m=_num(r.get("x_m")),
                answered=v is not None,
                T_S_C=_matrix(v.T_S_C) if v else None,
                camera=camera_json(v.camera) if v else None,
            )
        for r in integrity.records_under(e, "capture"):
            p = r.get("path")
            if not isinstance(p, str) or p in closeups:
                continue
            v = pose.get(p)
            pan, tilt = _num(r.get("pan_rad")), _num(r.get("tilt_rad"))
            closeups[p] = m.Closeup(
                path=p,
                sha256=have.get(p),
                pan_deg=None if pan is None else math.degrees(pan),
                tilt_deg=None if tilt is None else math.degrees(tilt),
                x_m=_num(r.get("x_m")),
                T_S_C=_matrix(v.T_S_C) if v else None,
                camera=camera_json(v.camera) if v else None,
            )
    for f in run.findings.findings:
        for c in f.closeups:
            row = closeups.get(c.path)
            if row is None:
                v = pose.get(c.path)
                row = m.Closeup(
                    path=c.path,
                    sha256=have.get(c.path),
                    T_S_C=_matrix(v.T_S_C) if v else None,
                    camera=camera_json(v.camera) if v else None,
                )
                closeups[c.path] = row
            row.pan_deg = c.pan_deg if c.pan_deg is not None else row.pan_deg
            row.tilt_deg = c.tilt_deg if c.tilt_deg is not None else row.tilt_deg
            row.x_m = c.x_m if c.x_m is not None else row.x_m
    # An image that is not there looked at nothing.
    for fr in frames.values():
        if fr.path not in have:
            fr.T_S_C, fr.answered = None, False
    for cu in closeups.values():
        if cu.path not in have:
            cu.T_S_C = None
    return list(frames.values()), list(closeups.values())


def _finding_rows(run: RunFolder) -> list[m.Finding]:
    rows = []
    for f in run.findings.findings:
        e = f.extent
        rows.append(
            m.Finding(
                finding_key=f.id,
                scene=scene_of(f),
                waypoint=f.waypoint,
                label=f.label,
                kind=f.kind,
                description=f.description,
                rationale=f.rationale,
                confidence=f.confidence,
                x_m=f.x_m,
                clock=f.clock,
                clock_label=f.clock_label,
                x_min_m=e.x_min_m if e else None,
                x_max_m=e.x_max_m if e else None,
                angle_start_rad=e.angle_start_rad if e else None,
                angle_end_rad=e.angle_end_rad if e else None,
                size_along_m=f.size_m[0] if f.size_m else None,
                size_around_m=f.size_m[1] if f.size_m else None,
                data=f.model_dump(mode="json", by_alias=True),
            )
        )
    return rows


def _check_existing(existing: m.Inspection, scan: RunScan, culvert_id: str) -> None:
    """Refuse a run whose mission is imported already, for another culvert or changed."""
    if existing.culvert_id != culvert_id:
        raise ArchiveError(
            f"{scan.root}: mission {existing.mission_id} is already inspection {existing.id} "
            f"of culvert {existing.culvert_id!r}, not of {culvert_id!r}"
        )
    if existing.manifest_sha256 != scan.manifest_sha256:
        raise _refuse_changed(existing, scan)


def _check_scene(culvert: m.Culvert, culvert_id: str, run: RunFolder) -> None:
    if culvert.scene and run.scene and culvert.scene != run.scene:
        raise ArchiveError(
            f"{run.path}: the run inspected scene {run.scene!r}, but culvert {culvert_id!r} is "
            f"registered for scene {culvert.scene!r}: pass the culvert this run inspected"
        )


def _check_culvert(session: Session, culvert_id: str, run: RunFolder) -> m.Culvert:
    # Locks the culvert's row on PostgreSQL, so imports into one culvert take turns.
    culvert = session.scalars(
        select(m.Culvert).where(m.Culvert.id == culvert_id).with_for_update()
    ).one_or_none()
    if culvert is None:
        raise ArchiveError(
            f"no culvert {culvert_id!r} in the archive: register it first with "
            f"`culvert-vision archive culvert add {culvert_id} --name ... --length ... "
            "--diameter ...` (or `archive culvert add --from-yaml SCENE.yaml`)"
        )
    _check_scene(culvert, culvert_id, run)
    return culvert


def _place(session: Session, culvert_id: str, insp: m.Inspection) -> None:
    """Set ``insp.seq`` by start time among the culvert's inspections (an inspection without a
    start time goes last), shifting the later ones up by one."""
    n = session.scalar(
        select(func.count()).select_from(m.Inspection).where(m.Inspection.culvert_id == culvert_id)
    )
    insp.seq = int(n or 0)
    if insp.started_at is None:
        return
    later = session.scalars(
        select(m.Inspection)
        .where(
            m.Inspection.culvert_id == culvert_id,
            m.Inspection.started_at.is_not(None),
            m.Inspection.started_at > insp.started_at,
        )
        .order_by(m.Inspection.seq.desc())
    ).all()
    if later:
        insp.seq = min(i.seq for i in later)
        for i in later:  # highest first
            i.seq += 1
        session.flush()


def import_run(
    session: Session,
    store: BlobStore | str | Path,
    run_dir: str | Path,
    culvert_id: str,
    *,
    imported_by: int | None = None,
    history_config: HistoryConfig | None = None,
    workers: int | None = None,
) -> ImportResult:
    """Import a run folder as an inspection of ``culvert_id`` (module docstring). The caller
    owns the transaction (``with archive.session() as s``); on any error nothing is kept."""
    store = store if isinstance(store, BlobStore) else BlobStore(store)
    scan = scan_run(run_dir)
    try:
        run = read_run(scan.root)
    except (FindingsError, FileNotFoundError) as exc:
        raise ArchiveError(f"cannot import {scan.root}: {exc}") from exc
    notes = verify_recorded(scan)
    refuse_before_storing(session, scan, run, culvert_id)
    # Images are encoded before the first statement, so the transaction (which on SQLite holds
    # the write lock from its start) stays short. A re-import finds every content stored.
    written: dict[str, tuple[str, tuple[int, int]]] = {}
    try:
        blob_rows, added = store_new_contents(store, scan, workers, written)
        existing = session.scalars(
            select(m.Inspection).where(m.Inspection.mission_id == run.mission_id)
        ).one_or_none()
        if existing is not None:
            _check_existing(existing, scan, culvert_id)
            fixed = repair_blobs(session, store, scan)
            note = "already imported; nothing changed"
            if fixed:
                note = f"already imported; {fixed} damaged or missing blob(s) stored again"
            return ImportResult(existing, False, [note], 0, 0)

        _check_culvert(session, culvert_id, run)
        lock_store(session, exclusive=False)
        ensure_stored(store, scan)
        _add_blob_rows(session, store, scan, blob_rows)
        insp = add_inspection(
            session,
            culvert_id,
            run,
            scan,
            notes=notes,
            store_bytes_added=added,
            imported_by=imported_by,
            history_config=history_config,
        )
    except BaseException:
        discard_unlisted(session, store, written)
        raise
    return ImportResult(insp, True, list(insp.notes), scan.run_bytes, added)


def add_inspection(
    session: Session,
    culvert_id: str,
    run: RunFolder,
    scan: RunScan | None,
    *,
    notes: list[str] | None = None,
    store_bytes_added: int = 0,
    imported_by: int | None = None,
    history_config: HistoryConfig | None = None,
) -> m.Inspection:
    """The rows of one inspection from a read run folder, and its step of the culvert's tracks.
    ``scan`` lists the files already in the store; None for a run held in memory (the
    benchmark's synthetic inspections), whose images are taken as the journal names them."""
    rig, rig_note = run.rig, run.rig_note
    circle, circle_source = run_circle(run)
    views = run_views(run, rig)
    notes = list(notes or []) + list(run.notes) + ([rig_note] if rig_note else [])
    if scan is not None:
        notes += scan_notes(scan)
        have: dict[str, str | None] = {f.path: f.sha256 for f in scan.files}
        manifest = scan.manifest_sha256
    else:
        have = dict.fromkeys(recorded_hashes(run))
        manifest = hashlib.sha256(json.dumps(run.findings.to_json()).encode()).hexdigest()
    summary = run.findings.summary
    frames, closeups = _images(run, views, have)
    insp = m.Inspection(
        culvert_id=culvert_id,
        mission_id=run.mission_id,
        run_name=run.path.name,
        started_at=run.started(),
        imported_by=imported_by,
        manifest_sha256=manifest,
        status=str(summary.status),
        scene=run.scene,
        length_covered_m=summary.length_covered_m,
        radius_m=circle.radius_m,
        center_y_m=circle.center_y_m,
        center_z_m=circle.center_z_m,
        circle_source=circle_source,
        n_findings=len(run.findings.findings),
        n_frames=len(frames),
        n_closeups=len(closeups),
        run_bytes=scan.run_bytes if scan else 0,
        store_bytes_added=store_bytes_added,
        mission=run.mission or {},
        summary=summary.model_dump(mode="json"),
    )
    _place(session, culvert_id, insp)
    if scan is not None:
        insp.files = [
            m.InspectionFile(path=f.path, sha256=f.sha256, size_bytes=f.size_bytes)
            for f in scan.files
        ]
    insp.frames = frames
    insp.closeups = closeups
    insp.findings = _finding_rows(run)
    # Linked while the rows are pending: on a flushed finding, assigning its close-ups loads
    # the (empty) collection first, one SELECT per finding.
    by_path = {c.path: c for c in closeups}
    for frow, f in zip(insp.findings, run.findings.findings, strict=True):
        frow.closeups = [by_path[c.path] for c in f.closeups if c.path in by_path]
    session.add(insp)
    try:
        session.flush()
    except IntegrityError as exc:
        raise ArchiveError(
            f"{run.path}: mission {run.mission_id} was imported at the same time by another "
            "import; run the import again (it will find that inspection)"
        ) from exc
    notes += update_tracks(session, insp, history_config)
    insp.notes = notes
    session.flush()
    return insp


def scan_notes(scan: RunScan) -> list[str]:
    return [f"not archived (derived or left over): {_few(scan.skipped)}"] if scan.skipped else []
