"""Writing a stored inspection back out as a run folder (for the report, or to hand a run to
someone): every archived file at its path, from the blob store.

Files kept as they were (raw, gzip) come back byte for byte; images the store re-encoded come
back as PNGs of the identical pixels (their bytes differ from the mission's PNG, their sha256
in ``Blob.pixels_sha256`` does not).
"""

from __future__ import annotations

import os
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from culvert_vision.archive import models as m
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.store import BlobStore


def materialize_run(
    session: Session, store: BlobStore | str | Path, inspection_id: int, dest: str | Path
) -> Path:
    """Write inspection ``inspection_id``'s files under ``dest`` (created; must be empty or
    absent) and return it. Paths are checked to stay inside ``dest``."""
    store = store if isinstance(store, BlobStore) else BlobStore(store)
    insp = session.scalars(
        select(m.Inspection)
        .where(m.Inspection.id == inspection_id)
        .options(selectinload(m.Inspection.files).selectinload(m.InspectionFile.blob))
    ).one_or_none()
    if insp is None:
        raise ArchiveError(f"no inspection {inspection_id} in the archive")
    out = Path(dest)
    if out.exists() and any(out.iterdir()):
        raise ArchiveError(f"{out} is not empty: give a new folder to write the run into")
    out.mkdir(parents=True, exist_ok=True)
    root = out.resolve()
    for f in insp.files:
        target = (root / f.path).resolve()
        if not target.is_relative_to(root):
            raise ArchiveError(f"stored path {f.path!r} leaves the run folder; not written")
        target.parent.mkdir(parents=True, exist_ok=True)
        data = store.read_checked(f.blob)
        tmp = target.with_name(f".tmp-{target.name}")
        tmp.write_bytes(data)
        os.replace(tmp, target)
    return out
