"""Importing run folders: two (and three) inspections of culvert-110 give the tracks the
report's history gives (new, persisting, grown, resolved), stored and updated incrementally;
the same run twice is one inspection; a changed run is refused and nothing is written; the
store keeps images losslessly and smaller. On SQLite and PostgreSQL."""

from __future__ import annotations

import io
import json
import shutil
import threading
from pathlib import Path
from typing import Any

import pytest
from archive_runs import GROWN, NEW_X_M, OFFSETS_M, RESOLVED, culvert_110_series
from PIL import Image
from sqlalchemy import func, select

from culvert_vision.archive import models as m
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.export import materialize_run
from culvert_vision.archive.importer import import_run
from culvert_vision.archive.store import BlobStore
from culvert_vision.report.history_io import history_of_runs


@pytest.fixture(scope="module")
def series(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], list[str]]:
    return culvert_110_series(tmp_path_factory.mktemp("c110"), n=3)


@pytest.fixture
def archive(db_url: str, tmp_path: Path) -> Any:
    a = init_archive(db_url, tmp_path / "store")
    with a.session() as s:
        add_culvert(s, parse_spec({"id": "culvert-110", "scene": "culvert-110"}))
    yield a
    a.dispose()


def _import(a: Archive, run: Path) -> tuple[int, bool]:
    with a.session() as s:
        r = import_run(s, a.store_root, run, "culvert-110")
        return r.inspection.id, r.created


def _tracks(a: Archive) -> dict[str, list[tuple[int, str, str | None]]]:
    """Per track key: (seq, status, finding key) per inspection."""
    with a.session() as s:
        rows = s.execute(
            select(m.Track.track_key, m.TrackEntry.seq, m.TrackEntry.status, m.Finding.finding_key)
            .join(m.TrackEntry, m.TrackEntry.track_id == m.Track.id)
            .outerjoin(m.Finding, m.Finding.id == m.TrackEntry.finding_id)
            .order_by(m.Track.track_key, m.TrackEntry.seq)
        ).all()
    out: dict[str, list[tuple[int, str, str | None]]] = {}
    for key, seq, status, fkey in rows:
        out.setdefault(key, []).append((seq, status, fkey))
    return out


def _reference(runs: list[Path]) -> dict[str, list[tuple[int, str, str | None]]]:
    h = history_of_runs(runs).to_json()
    return {
        t["id"]: [(e["run"], e["status"], e["finding_id"]) for e in t["entries"]]
        for t in h["tracks"]
    }


def test_two_inspections_of_culvert_110(archive: Archive, series: Any) -> None:
    runs, ids = series
    _, created = _import(archive, runs[0])
    assert created
    second, created = _import(archive, runs[1])
    assert created
    tracks = _tracks(archive)
    by_first_finding = {v[0][2]: v for v in tracks.values()}
    # Base defects: grown, resolved (imaged, not found), the others persisting.
    assert by_first_finding[ids[GROWN]][1][1] == "grown"
    assert by_first_finding[ids[RESOLVED]][1] == (1, "resolved", None)
    for i, fid in enumerate(ids):
        if i not in (GROWN, RESOLVED):
            assert by_first_finding[fid] == [(0, "baseline", fid), (1, "persisting", fid)]
    new = [v for v in tracks.values() if v[0][0] == 1]
    assert new == [[(1, "new", "W09-R9")]]
    with archive.session() as s:
        b = s.get(m.Inspection, second)
        assert b is not None
        assert b.seq == 1 and abs(b.offset_m - OFFSETS_M[1]) < 0.05
        assert b.track_counts["grown"] == 1 and b.track_counts["new"] == 1
        assert b.track_counts["resolved"] == 1 and b.track_counts["persisting"] == 6
        new_track = s.scalars(select(m.Track).where(m.Track.first_seq == 1)).one()
        assert abs(0.5 * (new_track.x_min_m + new_track.x_max_m) - float(NEW_X_M[1])) < 0.05
        grown = s.scalars(select(m.Track).where(m.Track.status == "grown")).one()
        assert grown.area_growth_since_first == pytest.approx(1.6 * 1.4, rel=1e-6)
    # Exactly what `culvert-vision history` computes from the two run folders.
    assert tracks == _reference(runs[:2])


def test_third_inspection_updates_incrementally(archive: Archive, series: Any) -> None:
    runs, _ = series
    _import(archive, runs[0])
    _import(archive, runs[1])
    with archive.session() as s:
        before = {
            e.id: (e.track_id, e.seq, e.status, json.dumps(e.data, sort_keys=True))
            for e in s.scalars(select(m.TrackEntry))
        }
    _import(archive, runs[2])
    with archive.session() as s:
        after = {
            e.id: (e.track_id, e.seq, e.status, json.dumps(e.data, sort_keys=True))
            for e in s.scalars(select(m.TrackEntry))
        }
    # Inspections 1 and 2's entries are untouched; only inspection 3's were added.
    assert {k: v for k, v in after.items() if k in before} == before
    assert {v[1] for k, v in after.items() if k not in before} == {2}
    assert _tracks(archive) == _reference(runs)


def test_out_of_order_import_recomputes_later_tracks(archive: Archive, series: Any) -> None:
    runs, _ = series
    for run in (runs[0], runs[2], runs[1]):  # the middle inspection arrives last
        _import(archive, run)
    with archive.session() as s:
        seqs = dict(s.execute(select(m.Inspection.mission_id, m.Inspection.seq)).all())
    assert seqs == {runs[0].name: 0, runs[1].name: 1, runs[2].name: 2}
    assert _tracks(archive) == _reference(runs)


def test_same_run_twice_is_one_inspection(archive: Archive, series: Any) -> None:
    runs, _ = series
    first, _ = _import(archive, runs[0])
    with archive.session() as s:
        n_blobs = s.scalar(select(func.count()).select_from(m.Blob))
    again, created = _import(archive, runs[0])
    assert (again, created) == (first, False)
    with archive.session() as s:
        assert s.scalar(select(func.count()).select_from(m.Inspection)) == 1
        assert s.scalar(select(func.count()).select_from(m.Blob)) == n_blobs
    # report.html and findings.csv are derived: writing them again changes nothing.
    (runs[0] / "report.html").write_text("<html>regenerated</html>")
    assert _import(archive, runs[0]) == (first, False)


def test_changed_run_is_refused_and_nothing_written(
    archive: Archive, series: Any, tmp_path: Path
) -> None:
    runs, _ = series
    copy = shutil.copytree(runs[0], tmp_path / runs[0].name)
    _import(archive, copy)
    with archive.session() as s:
        counts = [
            s.scalar(select(func.count()).select_from(t))
            for t in (m.Inspection, m.Finding, m.Blob, m.TrackEntry)
        ]
    # An edited finding (findings.json changed) and an extra file: refused, listed.
    doc = json.loads((copy / "findings.json").read_text())
    doc["findings"][0]["label"] = "Not Confirmed"
    (copy / "findings.json").write_text(json.dumps(doc))
    (copy / "notes.txt").write_text("added later")
    with pytest.raises(ArchiveError, match=r"changed: findings\.json; added: notes\.txt"):
        _import(archive, copy)
    with archive.session() as s:
        assert [
            s.scalar(select(func.count()).select_from(t))
            for t in (m.Inspection, m.Finding, m.Blob, m.TrackEntry)
        ] == counts


def test_image_not_matching_the_journal_is_refused(
    archive: Archive, series: Any, tmp_path: Path
) -> None:
    runs, _ = series
    copy = shutil.copytree(runs[1], tmp_path / runs[1].name)
    img = Image.open(copy / "frames" / "W03.png").convert("RGB")
    img.putpixel((0, 0), (255, 0, 0))
    img.save(copy / "frames" / "W03.png")
    with pytest.raises(ArchiveError, match=r"sha256 the mission recorded \(frames/W03\.png\)"):
        _import(archive, copy)
    with archive.session() as s:
        assert s.scalar(select(func.count()).select_from(m.Inspection)) == 0


def test_unknown_culvert_and_wrong_scene(archive: Archive, series: Any) -> None:
    runs, _ = series
    with archive.session() as s, pytest.raises(ArchiveError, match="archive culvert add"):
        import_run(s, archive.store_root, runs[0], "culvert-999")
    with archive.session() as s:
        add_culvert(s, parse_spec({"id": "smoke", "scene": "smoke"}))
    with archive.session() as s, pytest.raises(ArchiveError, match="registered for scene"):
        import_run(s, archive.store_root, runs[0], "smoke")


def test_store_is_lossless_and_smaller(archive: Archive, series: Any, tmp_path: Path) -> None:
    runs, _ = series
    insp_id, _ = _import(archive, runs[0])
    store = BlobStore(archive.store_root)
    with archive.session() as s:
        insp = s.get(m.Inspection, insp_id)
        assert insp is not None
        images = [f for f in insp.files if f.path.endswith(".png")]
        assert images
        for f in images:
            with (
                Image.open(runs[0] / f.path) as orig,
                Image.open(io.BytesIO(store.read_stored(f.blob.stored_path))) as kept,
            ):
                assert kept.mode == orig.mode and kept.tobytes() == orig.tobytes()
            assert f.blob.stored_bytes <= f.blob.size_bytes
        assert 0 < insp.store_bytes_added < insp.run_bytes
        out = materialize_run(s, store, insp_id, tmp_path / "out")
    # Non-image files come back byte for byte, images pixel for pixel.
    for name in ("findings.json", "journal.jsonl", "mission.json"):
        assert (out / name).read_bytes() == (runs[0] / name).read_bytes()
    with Image.open(out / "frames/W00.png") as a, Image.open(runs[0] / "frames/W00.png") as b:
        assert a.tobytes() == b.tobytes()


def test_concurrent_imports_into_one_culvert(archive: Archive, series: Any) -> None:
    """Three robots' runs of one culvert arriving at once (sharing identical files): each
    import waits for the culvert (its row lock on PostgreSQL, the write lock on SQLite), and
    the tracks are those of the runs in time order."""
    runs, _ = series
    errors: list[BaseException] = []

    def go(run: Path) -> None:
        try:
            _import(archive, run)
        except BaseException as exc:  # reported below, with the thread's error
            errors.append(exc)

    threads = [threading.Thread(target=go, args=(r,)) for r in reversed(runs)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    assert _tracks(archive) == _reference(runs)


def test_imported_record_cannot_be_edited(archive: Archive, series: Any) -> None:
    runs, _ = series
    insp_id, _ = _import(archive, runs[0])
    with pytest.raises(ArchiveError, match="immutable"), archive.session() as s:
        f = s.scalars(select(m.Finding).where(m.Finding.inspection_id == insp_id)).first()
        assert f is not None
        f.label = "Not Confirmed"
    with (
        pytest.raises(ArchiveError, match=r"immutable once imported .*mission_id"),
        archive.session() as s,
    ):
        insp = s.get(m.Inspection, insp_id)
        assert insp is not None
        insp.mission_id = "another"
    with archive.session() as s:
        f = s.scalars(select(m.Finding).where(m.Finding.inspection_id == insp_id)).first()
        assert f is not None and f.label == "Confirmed"


def test_findings_keep_their_closeups(archive: Archive, series: Any) -> None:
    """Each finding is linked to the close-ups findings.json names for it (linked while the
    rows are new, so the import does not load each finding's empty collection first)."""
    from culvert_vision.runfolder import read_run

    runs, _ = series
    run = read_run(runs[0])
    want = {f.id: sorted(c.path for c in f.closeups) for f in run.findings.findings}
    assert any(want.values())
    iid, _ = _import(archive, runs[0])
    with archive.sessions() as s:
        rows = s.execute(
            select(m.Finding.finding_key, m.Closeup.path)
            .join(m.FindingCloseup, m.FindingCloseup.finding_id == m.Finding.id)
            .join(m.Closeup, m.Closeup.id == m.FindingCloseup.closeup_id)
            .where(m.Finding.inspection_id == iid)
        ).all()
    got: dict[str, list[str]] = {k: [] for k in want}
    for key, path in rows:
        got[key].append(path)
    assert {k: sorted(v) for k, v in got.items()} == want
