"""Backups that restore, and the check that says so: ``archive backup`` then ``archive
restore`` into an empty database and store gives back every row, every blob (read back the
same) and the same review metrics, and ``archive check`` finds it consistent; a second backup
after one more import copies only the new blobs; a damaged backup or a non-empty target is
refused before anything is written; ``archive check`` names a damaged blob, a half inspection
and running sums that do not match the reviews. On SQLite and PostgreSQL."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from archive_runs import culvert_110_series
from sqlalchemy import delete, select, text, update
from typer.testing import CliRunner

from culvert_vision.archive import models as m
from culvert_vision.archive.backup import MANIFEST, STORE_DIR, backup_archive, restore_archive
from culvert_vision.archive.check import check_archive
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive, open_archive
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.importer import import_run
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.store import BlobStore
from culvert_vision.archive.testing import temporary_database
from culvert_vision.cli.main import build_app

#: what must come back whole (the rows' own columns, ids included)
TABLES = (
    m.Culvert,
    m.Inspection,
    m.InspectionFile,
    m.Finding,
    m.Frame,
    m.Closeup,
    m.Blob,
    m.Track,
    m.TrackEntry,
    m.User,
    m.FindingReview,
    m.SceneReview,
    m.ReviewSums,
    m.ReviewGroupSums,
)


@pytest.fixture(scope="module")
def series(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    runs, _ = culvert_110_series(tmp_path_factory.mktemp("backup-c110"), n=2)
    return runs


@pytest.fixture
def empty_db(db_url: str, request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A second empty database on the same server kind as ``db_url``."""
    if db_url.startswith("sqlite"):
        yield f"sqlite:///{tmp_path / 'restored' / 'archive.db'}"
        return
    with temporary_database(request.getfixturevalue("postgres_server")) as url:
        yield url


def _reviewed_archive(db_url: str, store: Path, run: Path) -> Archive:
    """An archive of one imported run, with two reviewers' answers."""
    a = init_archive(db_url, store)
    with a.session() as s:
        add_culvert(s, parse_spec({"id": "culvert-110", "scene": "culvert-110"}))
        import_run(s, a.store_root, run, "culvert-110")
    with a.session() as s:
        for k, group in enumerate(("NAE", None)):
            s.add(
                m.User(username=f"r{k}", password_hash="x", role="reviewer", reviewer_group=group)
            )
        s.flush()
        users = list(s.scalars(select(m.User).order_by(m.User.id)))
        findings = list(s.scalars(select(m.Finding).order_by(m.Finding.id)))
        for k, f in enumerate(findings):
            for u in users:
                verdict = m.VERDICTS[(k + u.id) % len(m.VERDICTS)]
                rv.save_finding_review(s, u, f.id, verdict, description_score=k % 4 or None)
        rv.save_scene_review(s, users[0], findings[0].inspection_id, findings[0].scene, True)
    return a


def _rows(a: Archive) -> dict[str, list[tuple[Any, ...]]]:
    out = {}
    with a.session() as s:
        for model in TABLES:
            rows = s.execute(select(*model.__table__.columns)).all()
            out[model.__tablename__] = sorted(tuple(map(str, r)) for r in rows)
    return out


def _blobs_read(a: Archive) -> dict[str, bytes]:
    store = BlobStore(a.store_root)
    with a.session() as s:
        return {b.sha256: store.read(b.stored_path, b.encoding) for b in s.scalars(select(m.Blob))}


def test_backup_then_restore_gives_back_the_same_archive(
    db_url: str, empty_db: str, series: list[Path], tmp_path: Path
) -> None:
    a = _reviewed_archive(db_url, tmp_path / "store", series[0])
    try:
        rep = backup_archive(db_url, tmp_path / "backup")
        assert rep.blobs > 20 and rep.copied == rep.blobs and rep.reused == 0
        before, blobs_before = _rows(a), _blobs_read(a)
        with a.session() as s:
            metrics_before = rv.metrics_summary(s)
    finally:
        a.dispose()

    restored = restore_archive(tmp_path / "backup", empty_db, tmp_path / "store2")
    assert restored.check["ok"], restored.check
    b = open_archive(empty_db)
    try:
        assert b.store_root == (tmp_path / "store2").resolve()
        assert _rows(b) == before
        assert _blobs_read(b) == blobs_before  # every download the same bytes
        with b.session() as s:
            assert rv.metrics_summary(s) == metrics_before
        rep2 = check_archive(b)
        assert rep2.ok and rep2.counts["blobs_read"] == rep.blobs
    finally:
        b.dispose()


def test_a_second_backup_copies_only_the_new_blobs(
    db_url: str, series: list[Path], tmp_path: Path
) -> None:
    a = _reviewed_archive(db_url, tmp_path / "store", series[0])
    try:
        first = backup_archive(db_url, tmp_path / "backup")
        with a.session() as s:
            import_run(s, a.store_root, series[1], "culvert-110")
            n_blobs = len(list(s.scalars(select(m.Blob.sha256))))
    finally:
        a.dispose()
    second = backup_archive(db_url, tmp_path / "backup")
    assert second.blobs == n_blobs > first.blobs
    assert second.reused == first.blobs
    assert second.copied == n_blobs - first.blobs
    doc = json.loads((tmp_path / "backup" / MANIFEST).read_text())
    assert [h["copied"] for h in doc["history"]] == [first.copied, second.copied]


def test_restore_refuses_a_damaged_backup_and_a_non_empty_target(
    db_url: str, empty_db: str, series: list[Path], tmp_path: Path
) -> None:
    a = _reviewed_archive(db_url, tmp_path / "store", series[0])
    a.dispose()
    backup_archive(db_url, tmp_path / "backup")
    # the archive itself is not empty: refused, naming it
    with pytest.raises(ArchiveError, match="already holds tables"):
        restore_archive(tmp_path / "backup", db_url, tmp_path / "elsewhere")
    # one blob of the backup damaged: refused before anything is written
    victim = sorted((tmp_path / "backup" / STORE_DIR).rglob("*.webp"))[0]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(ArchiveError, match=r"damaged.*" + victim.name[:12]):
        restore_archive(tmp_path / "backup", empty_db, tmp_path / "store2")
    assert not (tmp_path / "store2").exists() or not any((tmp_path / "store2").iterdir())


def test_check_names_a_damaged_blob_a_half_inspection_and_wrong_sums(
    db_url: str, series: list[Path], tmp_path: Path
) -> None:
    a = _reviewed_archive(db_url, tmp_path / "store", series[0])
    try:
        assert check_archive(a).ok
        with a.session() as s:
            blob = s.scalars(select(m.Blob).where(m.Blob.encoding == "gzip")).first()
            assert blob is not None
            ins_id = s.scalar(select(m.Inspection.id))
            frame_id = s.scalar(select(m.Frame.id).where(m.Frame.inspection_id == ins_id))
            s.execute(delete(m.Frame).where(m.Frame.id == frame_id))
            s.execute(update(m.ReviewSums).values(rois=m.ReviewSums.rois + 1))
        p = BlobStore(a.store_root).path_of(blob.stored_path)
        p.write_bytes(p.read_bytes()[:-7])
        rep = check_archive(a)
        assert not rep.ok
        assert any(blob.stored_path in x and "damaged" in x for x in rep.problems["blobs"])
        assert any("frames" in x and "half imported" in x for x in rep.problems["inspections"])
        assert any("rois" in x for x in rep.problems["running sums"])
        assert rep.problems["tracks"] == []
    finally:
        a.dispose()


def test_the_cli_backs_up_restores_and_checks(
    db_url: str, empty_db: str, series: list[Path], tmp_path: Path
) -> None:
    if not db_url.startswith("sqlite"):
        pytest.skip("the PostgreSQL path is the same code, tested above")
    a = _reviewed_archive(db_url, tmp_path / "store", series[0])
    a.dispose()
    app, runner = build_app(), CliRunner()
    res = runner.invoke(app, ["archive", "backup", "--db", db_url, "--out", str(tmp_path / "b")])
    assert res.exit_code == 0, res.output
    assert "copied" in res.output
    res = runner.invoke(
        app, ["archive", "restore", str(tmp_path / "b"), "--db", empty_db, "--json"]
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["check"]["ok"] is True
    res = runner.invoke(app, ["archive", "check", "--db", empty_db])
    assert res.exit_code == 0 and "consistent" in res.output, res.output
    with open_archive(empty_db).session() as s:
        s.execute(text("UPDATE review_sums SET missed = missed + 3"))
    res = runner.invoke(app, ["archive", "check", "--db", empty_db])
    assert res.exit_code == 2 and "missed" in res.output, res.output
    res = runner.invoke(app, ["archive", "restore", str(tmp_path / "nothing"), "--db", empty_db])
    assert res.exit_code == 2 and "not an archive backup" in res.output, res.output
