"""A push into the archive: what a manifest finds (the culvert, an earlier import of the same
run, the files already staged) and the import of a push whose files have all arrived
(:func:`~culvert_vision.archive.importer.import_run` over the staged run folder)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from culvert_vision.archive.models import Culvert, Inspection
from culvert_vision.archive.services.staging import (
    Limits,
    Manifest,
    PushError,
    Staging,
    no_space,
)
from culvert_vision.archive.store import BlobStore


def imported_push(s: Session, push_id: str, culvert_id: str | None = None) -> dict[str, Any] | None:
    """The commit answer of a push whose run is already an inspection (another robot's push
    of the same run, or this push's own commit before a lost answer), else None."""
    done = s.execute(
        select(Inspection.id, Inspection.mission_id, Inspection.culvert_id).where(
            Inspection.manifest_sha256 == push_id
        )
    ).first()
    if done is None:
        return None
    return {
        "inspection_id": done[0],
        "created": False,
        "notes": [],
        "culvert_id": culvert_id or done[2],
        "mission_id": done[1],
    }


def start_push(s: Session, staging: Staging, m: Manifest, limits: Limits) -> dict[str, Any]:
    """The answer to a manifest: the inspection when this run was imported already, else the
    push opened in staging with the files that are missing, present and partly sent."""
    if s.get(Culvert, m.culvert_id) is None:
        raise PushError(
            f"the archive has no culvert {m.culvert_id!r}: an admin "
            "adds it with `culvert-vision archive culvert add`",
            404,
        )
    done = imported_push(s, m.push_id, m.culvert_id)
    if done is not None:
        return {
            "push_id": m.push_id,
            "inspection_id": done["inspection_id"],
            "mission_id": done["mission_id"],
            "missing": [],
            "present": [f.path for f in m.files],
            "imported": True,
        }
    staging.sweep(limits.upload_max_age_s)
    staging.open(m)
    present = staging.present(m)
    return {
        "push_id": m.push_id,
        "inspection_id": None,
        "imported": False,
        "missing": [f.path for f in m.files if f.path not in present],
        "present": sorted(present),
        # missing files of which some bytes arrived: send from there
        "partial": staging.partials(m),
    }


def commit_push(s: Session, store: BlobStore, staging: Staging, m: Manifest) -> dict[str, Any]:
    """Import a push whose files have all arrived (409 naming the missing ones otherwise) in
    ``s``; the caller commits, then discards the staged folder (``staging.discard``)."""
    from culvert_vision.archive.importer import import_run

    present = staging.present(m)
    missing = [f.path for f in m.files if f.path not in present]
    if missing:
        raise PushError(f"{len(missing)} file(s) have not arrived: " + ", ".join(missing[:5]), 409)
    try:
        res = import_run(s, store, staging.run_dir(m), m.culvert_id)
    except OSError as exc:  # the transaction rolls back; the import removes what it wrote
        raise no_space(exc, "importing the run into the store") or exc from None
    if res.inspection.manifest_sha256 != m.push_id:  # staged files are verified
        raise PushError("the staged run differs from its manifest", 409)
    return {
        "inspection_id": res.inspection.id,
        "created": res.created,
        "notes": res.notes,
        "culvert_id": m.culvert_id,
        "mission_id": res.inspection.mission_id,
    }
