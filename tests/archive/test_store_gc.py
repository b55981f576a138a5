"""The store keeps no stray files: a refused import (changed run, unknown culvert, image not
matching the journal) writes nothing to it, an import that fails in its transaction removes
what it wrote (never a blob an inspection lists); ``archive gc`` lists and removes unlisted
blobs older than its grace period and stale push uploads, and finds missing or damaged
listed blobs. On SQLite and PostgreSQL."""

from __future__ import annotations

import gzip
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import pytest
from archive_runs import culvert_110_series
from sqlalchemy import select
from typer.testing import CliRunner

from culvert_vision.archive import importer
from culvert_vision.archive import models as m
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.importer import import_run
from culvert_vision.archive.store import BlobStore, encode_file
from culvert_vision.cli.main import build_app

DAY_S = 86400.0


@pytest.fixture(scope="module")
def series(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    runs, _ = culvert_110_series(tmp_path_factory.mktemp("gc-c110"), n=2)
    return runs


@pytest.fixture
def archive(db_url: str, tmp_path: Path) -> Any:
    a = init_archive(db_url, tmp_path / "store")
    with a.session() as s:
        add_culvert(s, parse_spec({"id": "culvert-110", "scene": "culvert-110"}))
    yield a
    a.dispose()


def _files(a: Archive) -> set[str]:
    return {rel for rel, _ in BlobStore(a.store_root).files()}


def _listed(a: Archive) -> dict[str, m.Blob]:
    with a.session() as s:
        return {b.stored_path: b for b in s.scalars(select(m.Blob))}


def test_refused_and_failed_imports_leave_no_stray_files(
    archive: Archive, series: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with archive.session() as s:
        import_run(s, archive.store_root, series[0], "culvert-110")
    before = _files(archive)
    assert before == set(_listed(archive))
    # a changed run: refused before a byte is stored (its new findings.json is not kept)
    changed = shutil.copytree(series[0], tmp_path / series[0].name)
    doc = json.loads((changed / "findings.json").read_text())
    doc["findings"][0]["rationale"] = "edited after the mission"
    (changed / "findings.json").write_text(json.dumps(doc))
    with pytest.raises(ArchiveError, match=r"changed: findings\.json"), archive.session() as s:
        import_run(s, archive.store_root, changed, "culvert-110")
    assert _files(archive) == before
    # an unknown culvert: refused in the transaction; what the import stored is removed
    with pytest.raises(ArchiveError, match="archive culvert add"), archive.session() as s:
        import_run(s, archive.store_root, series[1], "culvert-999")
    assert _files(archive) == before

    # a failure late in the transaction (the track update): the same
    def broken(*_: Any, **__: Any) -> list[str]:
        raise RuntimeError("track update failed")

    monkeypatch.setattr(importer, "update_tracks", broken)
    # (the session rolls back: pytest.raises outside it)
    with pytest.raises(RuntimeError, match="track update failed"), archive.session() as s:
        import_run(s, archive.store_root, series[1], "culvert-110")
    assert _files(archive) == before
    store = BlobStore(archive.store_root)
    for rel, b in _listed(archive).items():  # the first inspection's blobs are all whole
        assert len(store.read_stored(rel)) == b.stored_bytes
    monkeypatch.undo()
    with archive.session() as s:
        r = import_run(s, archive.store_root, series[1], "culvert-110")
        assert r.created and r.store_bytes_added > 0
    assert _files(archive) == set(_listed(archive)) > before


def test_a_failed_import_keeps_a_blob_another_import_wrote_again(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)
    enc = encode_file(b'{"a": 1}', "x.json")
    assert store.put(enc) > 0
    mark = store.mark(enc.stored_path)
    assert store.put(enc) == 0  # a second import finds it and reuses it
    assert store.discard({enc.stored_path: mark}) == 0  # so the first one's cleanup keeps it
    assert store.find(enc.sha256) == enc.stored_path
    assert store.discard({enc.stored_path: store.mark(enc.stored_path)}) == 1
    assert store.find(enc.sha256) is None


def _gc(db: str, *args: str) -> tuple[int, Any]:
    r = CliRunner().invoke(build_app(), ["archive", "gc", "--db", db, "--json", *args])
    try:
        # the JSON document, whatever was written to stderr around it (the error line)
        return r.exit_code, json.loads(r.output[r.output.index("{") : r.output.rindex("}") + 1])
    except ValueError:
        raise AssertionError(r.output) from None


def _age(p: Path, seconds: float) -> None:
    t = time.time() - seconds
    os.utime(p, (t, t))


def test_gc_removes_old_unlisted_blobs_and_stale_uploads_and_finds_damage(
    archive: Archive, series: list[Path], db_url: str
) -> None:
    with archive.session() as s:
        import_run(s, archive.store_root, series[0], "culvert-110")
    listed = _listed(archive)
    root = archive.store_root
    old = root / "blobs" / "ab" / ("ab" + "0" * 62 + ".webp")
    young = root / "blobs" / "cd" / ("cd" + "1" * 62)
    tmp = root / "blobs" / "ab" / ".tmp-crashed"
    for p in (old, young, tmp):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"left by a crashed import")
    _age(old, 2 * DAY_S)
    _age(tmp, 2 * DAY_S)
    stale = root / "incoming" / ("e" * 64)
    fresh = root / "incoming" / ("f" * 64)
    for d, age in ((stale, 8 * DAY_S), (fresh, 0.0)):
        (d / "partial").mkdir(parents=True)
        part = d / "partial" / ("9" * 64)
        part.write_bytes(b"x" * 100)
        _age(part, age)
        _age(d / "partial", age)
        _age(d, age)

    code, rep = _gc(db_url, "--dry-run")
    assert code == 0 and rep["dry_run"] and rep["ok"]
    assert sorted(rep["unlisted_files"]) == sorted(
        [old.relative_to(root).as_posix(), tmp.relative_to(root).as_posix()]
    )
    assert rep["stale_uploads"] == [f"incoming/{stale.name}"] and rep["kept_young"] == 1
    assert rep["checked"] == len(listed) and rep["unreferenced_blobs"] == []
    assert old.exists() and tmp.exists() and stale.exists()  # a dry run removes nothing

    code, rep = _gc(db_url)
    assert code == 0 and rep["bytes_freed"] == 2 * len(b"left by a crashed import")
    assert not old.exists() and not tmp.exists() and not stale.exists()
    assert young.exists() and fresh.exists()
    assert _files(archive) == set(listed) | {young.relative_to(root).as_posix()}
    # a grace period of 0 takes the young one too; a listed blob stays whatever its age
    for rel in listed:
        _age(root / rel, 30 * DAY_S)
    code, rep = _gc(db_url, "--grace-hours", "0")
    assert code == 0 and rep["unlisted_files"] == [young.relative_to(root).as_posix()]
    assert _files(archive) == set(listed)

    # damage: a gzip text whose content changed, a re-encoded image with other pixels, and
    # a missing file are reported (exit 2) and kept listed, never removed
    gz = next(b for b in listed.values() if b.encoding == "gzip")
    (root / gz.stored_path).write_bytes(gzip.compress(b"tampered"))
    img = next(b for b in listed.values() if b.encoding in ("webp-lossless", "png"))
    other = next(
        b for b in listed.values() if b.encoding == img.encoding and b.sha256 != img.sha256
    )
    shutil.copyfile(root / other.stored_path, root / img.stored_path)
    raw = next(b for b in listed.values() if b.encoding == "raw")
    (root / raw.stored_path).unlink()
    code, rep = _gc(db_url)
    assert code == 2 and not rep["ok"]
    assert rep["missing"] == [raw.stored_path]
    assert {d.split(":")[0] for d in rep["damaged"]} == {gz.stored_path, img.stored_path}
    assert (root / gz.stored_path).exists() and set(_listed(archive)) == set(listed)
    r = CliRunner().invoke(build_app(), ["archive", "gc", "--db", db_url, "--no-verify"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(build_app(), ["archive", "gc", "--db", db_url])
    assert r.exit_code == 2 and "restore the store" in " ".join(r.output.split())
