"""``inspect --revisit-archive --culvert ID``: the culvert's latest archived inspection as the
earlier run of a revisit, with its open tracks.

The inspection is written back out as a run folder (:func:`materialize_run`, kept under the
caller's folder and reused: a resumed revisit reads the same files), and every finding of it
that an open track (not ``resolved``) saw last is known by that track's key."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import selectinload

from culvert_vision.archive import models as m
from culvert_vision.archive.db import open_archive
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.export import materialize_run


def revisit_source(
    db: str | None, culvert_id: str, dest_root: str | Path
) -> tuple[Path, dict[str, str], str]:
    """(run folder, {finding id: track key} of the open tracks, a label of the source)."""
    archive = open_archive(db)
    try:
        with archive.session() as s:
            insp = s.scalars(
                select(m.Inspection)
                .where(m.Inspection.culvert_id == culvert_id)
                .order_by(m.Inspection.seq.desc())
                .limit(1)
            ).first()
            if insp is None:
                raise ArchiveError(
                    f"culvert {culvert_id!r} has no inspection in the archive: import one "
                    "(culvert-vision archive import) or revisit a run folder with --revisit"
                )
            dest = Path(dest_root) / f"archive-{culvert_id}-{insp.mission_id}"
            if not (dest / "findings.json").is_file():
                materialize_run(s, archive.store_root, insp.id, dest)
            tracks = s.scalars(
                select(m.Track)
                .where(m.Track.culvert_id == culvert_id, m.Track.status != "resolved")
                .options(selectinload(m.Track.entries))
            ).all()
            keys = {f.id: f.finding_key for f in insp.findings}
            by_finding: dict[str, str] = {}
            for t in tracks:
                e = next((e for e in t.entries if e.inspection_id == insp.id), None)
                if e is not None and e.finding_id in keys:
                    by_finding[keys[e.finding_id]] = t.track_key
            label = f"archive inspection {insp.seq} of {culvert_id} ({insp.mission_id})"
            return dest, by_finding, label
    finally:
        archive.dispose()
