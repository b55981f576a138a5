"""``culvert-vision archive gc``: the store's upkeep. Lists (and without ``--dry-run``
removes) what no inspection needs, and checks that what they need is whole:

- blob files no ``blobs`` row lists and temporary files, older than the grace period (a
  blob an import is writing right now is younger: its rows follow in its transaction);
- ``blobs`` rows (and their files) no inspection file, frame or close-up refers to, older
  than the grace period;
- push uploads (``incoming/``) untouched for longer than their own age limit;
- every listed blob read back: raw and gzip blobs by the sha256 of their original bytes,
  re-encoded images by the sha256 of their decoded pixels; missing or damaged ones are
  reported with the fix (restore the store from a backup), never removed.

A referenced blob is never removed, whatever its age, also while imports run: rows and files
are removed under the store lock taken alone (:func:`culvert_vision.archive.importer.
lock_store`), with the listing read again under it, and an import makes sure, under the same
lock taken shared, that every content it lists is in the store before it commits. An import
that fails removes at once the blobs it wrote that nothing lists
(:func:`culvert_vision.archive.importer.discard_unlisted`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sqlalchemy import delete, select, union

from culvert_vision.archive import models as m
from culvert_vision.archive.importer import lock_store
from culvert_vision.archive.services.staging import Staging
from culvert_vision.archive.store import BlobStore

if TYPE_CHECKING:
    from culvert_vision.archive.db import Archive

GRACE_HOURS = 24.0
UPLOAD_DAYS = 7.0


@dataclass
class GcReport:
    """What ``gc`` found (paths relative to the store) and did."""

    dry_run: bool
    unlisted_files: list[str] = field(default_factory=list)
    unreferenced_blobs: list[str] = field(default_factory=list)
    stale_uploads: list[str] = field(default_factory=list)
    kept_young: int = 0
    bytes_freed: int = 0
    checked: int = 0
    missing: list[str] = field(default_factory=list)
    damaged: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.missing and not self.damaged

    def to_json(self) -> dict[str, Any]:
        return {**self.__dict__, "ok": self.ok}


def blob_problem(store: BlobStore, blob: m.Blob) -> str | None:
    """Why a listed blob is not what its row says ("missing", "damaged: ..."), or None."""
    return store.problem(blob)


def _referenced(s: Any) -> set[str]:
    q: Any = union(
        select(m.InspectionFile.sha256),
        select(m.Frame.sha256).where(m.Frame.sha256.is_not(None)),
        select(m.Closeup.sha256).where(m.Closeup.sha256.is_not(None)),
    )
    return {str(v) for v in s.scalars(q)}


def collect(
    archive: Archive,
    *,
    grace_hours: float = GRACE_HOURS,
    upload_days: float = UPLOAD_DAYS,
    dry_run: bool = False,
    verify: bool = True,
    now: float | None = None,
) -> GcReport:
    """Sweep and check the archive's store (module docstring)."""
    now = time.time() if now is None else now
    cutoff = now - grace_hours * 3600.0
    store = BlobStore(archive.store_root)
    rep = GcReport(dry_run=dry_run)
    with archive.session() as s:
        lock_store(s, exclusive=True)
        blobs = {b.sha256: b for b in s.scalars(select(m.Blob))}
        referenced = _referenced(s)
        for sha, b in sorted(blobs.items()):
            if sha in referenced or b.created_at.timestamp() > cutoff:
                continue
            rep.unreferenced_blobs.append(b.stored_path)
            if not dry_run:
                s.execute(delete(m.Blob).where(m.Blob.sha256 == sha))
    gone = set(rep.unreferenced_blobs)
    # Files go after their rows are committed (a failed commit leaves no listed blob without
    # its file), under the store lock again with the listing read again: an import since may
    # have listed a content anew.
    with archive.session() as s:
        lock_store(s, exclusive=True)
        listed = set(s.scalars(select(m.Blob.stored_path)))
        for rel, p in store.files():
            if rel in listed:
                continue
            st = p.stat()
            if rel not in gone and st.st_mtime > cutoff:
                rep.kept_young += 1
                continue
            if rel not in gone:
                rep.unlisted_files.append(rel)
            if not dry_run:
                p.unlink(missing_ok=True)
            rep.bytes_freed += st.st_size
    rep.stale_uploads = Staging(archive.store_root / "incoming").sweep(
        upload_days * 86400.0, now=now, dry_run=dry_run
    )
    if verify:
        for b in sorted(blobs.values(), key=lambda b: b.stored_path):
            if b.stored_path in gone:
                continue
            rep.checked += 1
            why = blob_problem(store, b)
            if why == "missing":
                rep.missing.append(b.stored_path)
            elif why is not None:
                rep.damaged.append(f"{b.stored_path}: {why}")
    return rep
