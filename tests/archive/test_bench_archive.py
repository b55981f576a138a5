"""The archive benchmark's helpers (``benchmarks/archive.py``): its checkpoints, and that a
build cut off inside a culvert and resumed gives the archive an uninterrupted build gives."""

from __future__ import annotations

import importlib.util
import itertools
import json
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from sqlalchemy import create_engine, select, text

from culvert_vision.archive import models as m
from culvert_vision.archive.db import init_archive
from culvert_vision.archive.testing import PostgresUnavailable, TemporaryPostgres

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "archive.py"


@pytest.fixture(scope="module")
def bench() -> Iterator[ModuleType]:
    spec = importlib.util.spec_from_file_location("bench_archive", BENCH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_archive"] = mod
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("bench_archive", None)


@pytest.fixture
def worker(bench: ModuleType) -> Iterator[Any]:
    """The build worker's state in this process, undone afterwards (it times the importer's
    track update by wrapping it)."""

    def start(url: str) -> None:
        stop()
        bench._worker_init(url)

    def stop() -> None:
        if "timer" in bench._WORKER:
            bench._WORKER["timer"].__exit__(None, None, None)
            bench._WORKER["archive"].dispose()
            bench._WORKER.clear()

    yield start
    stop()


def test_chunks_cover_every_culvert_once(bench: ModuleType) -> None:
    for n_c, n_i, every in [(2000, 10, 2000), (60, 10, 200), (7, 3, 10), (5, 10, 3), (1, 1, 1)]:
        cs = bench.chunks(n_c, n_i, every)
        assert cs[0][0] == 0 and cs[-1][1] == n_c
        assert all(hi == lo2 for (_, hi), (lo2, _) in itertools.pairwise(cs))
        assert all(hi > lo for lo, hi in cs)
        assert all((hi - lo) * n_i <= max(every, n_i) * 1.5 for lo, hi in cs[:-1])
    assert len(bench.chunks(2000, 10, 2000)) == 10
    with pytest.raises(ValueError, match="checkpoint"):
        bench.chunks(10, 10, 0)


def test_checkpoints_survive_a_restart_and_sum_up(bench: ModuleType, tmp_path: Path) -> None:
    path = tmp_path / "sqlite" / "checkpoints.jsonl"
    points = bench.Checkpoints(path)
    points.add({"kind": "empty", "db_bytes": 1000})
    for hi, n, size, ts in [(2, 20, 3000, [0.1, 0.2]), (4, 40, 5400, [0.3, 0.4, 2.0])]:
        points.add(
            {
                "kind": "build",
                "culverts": hi,
                "inspections": n,
                "db_bytes": size,
                "chunk_build_s": 1.0,
                "imported": len(ts),
                "import": bench.spread(ts),
                "track_s": ts,
                "load": [3.0, 3.0, 3.0],
                "http_culvert_page_ms": 10.0 * hi,
            }
        )
    path.write_text(path.read_text() + "")  # what a cut-off run leaves: whole lines
    again = bench.Checkpoints(path)
    assert again.done(2) and again.done(4) and not again.done(6)
    s = bench.summary(again)
    assert s["inspections"] == 40
    assert s["db_bytes_per_inspection_by_checkpoint"] == [100.0, 120.0]
    assert s["track_update"]["n"] == 5 and s["track_update"]["max"] == 2.0
    assert s["track_update"]["median"] == 0.3
    assert s["http_culvert_page_ms"] == 40.0  # the last checkpoint's figures


def _tracks(url: str) -> list[tuple[Any, ...]]:
    a = init_archive(url)
    with a.sessions() as s:
        rows = s.execute(
            select(
                m.Track.culvert_id,
                m.Track.track_key,
                m.Track.status,
                m.TrackEntry.seq,
                m.TrackEntry.status,
                m.TrackEntry.coverage,
                m.TrackEntry.data,
            )
            .join(m.TrackEntry, m.TrackEntry.track_id == m.Track.id)
            .order_by(m.Track.culvert_id, m.Track.track_key, m.TrackEntry.seq)
        ).all()
        insp = s.execute(
            select(m.Inspection.mission_id, m.Inspection.seq, m.Inspection.offset_m).order_by(
                m.Inspection.mission_id
            )
        ).all()
    a.dispose()
    return [tuple(json.dumps(v, sort_keys=True) for v in r) for r in [*rows, *insp]]


def test_a_build_cut_off_inside_a_culvert_resumes_to_the_same_archive(
    bench: ModuleType, worker: Any, tmp_path: Path
) -> None:
    """Culvert 1 cut off after its first inspection, then built again: only the missing
    inspections are imported, and the tracks are those of a build never cut off."""
    whole = f"sqlite:///{tmp_path / 'whole.db'}"
    init_archive(whole, tmp_path / "s1").dispose()
    worker(whole)
    for c in (0, 1):
        imports, tracks, cpu = bench.build_culvert((c, 3))
        assert len(imports) == len(tracks) == len(cpu) == 3

    cut = f"sqlite:///{tmp_path / 'cut.db'}"
    init_archive(cut, tmp_path / "s2").dispose()
    worker(cut)
    bench.build_culvert((0, 3))
    spec, first = next(bench.culvert_inspections(1, 3, bench._WORKER["rig"]))
    a = bench._WORKER["archive"]
    with a.session() as s:
        bench.add_culvert(s, bench.parse_spec(spec))
    with a.session() as s:
        bench.imp.add_inspection(s, spec["id"], first, None)
    imports, _, _ = bench.build_culvert((1, 3))
    assert len(imports) == 2
    assert bench.build_culvert((1, 3)) == ([], [], [])  # complete: nothing again
    assert _tracks(cut) == _tracks(whole)
    assert len(_tracks(whole)) > 6


@pytest.mark.postgres
def test_a_kept_postgres_cluster_starts_again_with_its_data() -> None:
    """TemporaryPostgres(root=DIR): the cluster and its databases outlive stop() and a new
    server object, which starts from them (a resumed benchmark's PostgreSQL archive)."""
    # Not under pytest's tmp_path: the server runs as the postgres user, which must reach it.
    root = Path(tempfile.mkdtemp(prefix="cv-pg-kept-"))
    try:
        first = TemporaryPostgres(root=root)
        try:
            url = first.start()
        except PostgresUnavailable as exc:
            pytest.skip(str(exc))
        try:
            _sql(url, "CREATE TABLE kept (v integer)", "INSERT INTO kept VALUES (42)")
        finally:
            first.stop()
        assert (root / "data" / "PG_VERSION").is_file()
        second = TemporaryPostgres(root=root)
        url = second.start()
        try:
            assert _sql(url, "SELECT v FROM kept") == 42
        finally:
            second.stop()
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _sql(url: str, *statements: str) -> Any:
    e = create_engine(url)
    try:
        with e.begin() as c:
            for st in statements:
                out = c.execute(text(st))
            return out.scalar() if out.returns_rows else None
    finally:
        e.dispose()
