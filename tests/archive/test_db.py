"""The archive's database: migrations from empty and from the previous revision, on SQLite and
PostgreSQL; the schema the migrations build is the models' schema."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from culvert_vision.archive.db import (
    check_schema,
    current_revision,
    head_revision,
    init_archive,
    make_engine,
    open_archive,
    resolve_url,
)
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.models import Base


def test_upgrade_empty_database_matches_models(db_url: str, tmp_path: Path) -> None:
    archive = init_archive(db_url, tmp_path / "store")
    try:
        assert current_revision(archive.engine) == head_revision(archive.engine)
        with archive.engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        assert diff == [], f"migrations and models disagree: {diff}"
        check_schema(archive.engine)
    finally:
        archive.dispose()
    # Reopening finds the same store; init again is a no-op.
    again = open_archive(db_url)
    assert again.store_root == (tmp_path / "store").resolve()
    again.dispose()
    init_archive(db_url).dispose()


def test_open_refuses_a_missing_or_empty_database(tmp_path: Path) -> None:
    with pytest.raises(ArchiveError, match="archive init"):
        open_archive(f"sqlite:///{tmp_path / 'none.db'}")
    make_engine(f"sqlite:///{tmp_path / 'empty.db'}", create_dir=True).connect().close()
    with pytest.raises(ArchiveError, match="not an archive"):
        open_archive(f"sqlite:///{tmp_path / 'empty.db'}")


def test_url_resolution() -> None:
    assert resolve_url("some/dir/a.db").get_backend_name() == "sqlite"
    assert resolve_url("postgresql://u@h/db").drivername == "postgresql+psycopg"
    with pytest.raises(ArchiveError, match="SQLite or PostgreSQL"):
        resolve_url("mysql://u@h/db")


def test_upgrade_from_the_previous_revision_keeps_the_data(db_url: str, tmp_path: Path) -> None:
    """An archive at revision 0001 with an inspection in it upgrades to head: the data stays,
    the new indexes exist, and the next import steps the tracks on from what was there."""
    from archive_runs import culvert_110_series
    from sqlalchemy import func, inspect, select

    from culvert_vision.archive import models as m
    from culvert_vision.archive.culverts import add_culvert, parse_spec
    from culvert_vision.archive.db import upgrade
    from culvert_vision.archive.importer import import_run

    runs, _ = culvert_110_series(tmp_path / "runs", n=2)
    engine = make_engine(db_url, create_dir=True)
    upgrade(engine, "0001")
    assert current_revision(engine) == "0001"
    with pytest.raises(ArchiveError, match="archive upgrade"):
        check_schema(engine)
    engine.dispose()
    # Write at 0001 with the 0001 tables (the models' columns are the same; only indexes came).
    from sqlalchemy.orm import sessionmaker

    engine = make_engine(db_url)
    with sessionmaker(engine)() as s, s.begin():
        s.add(m.ArchiveSetting(key="store_path", value=str(tmp_path / "store")))
        add_culvert(s, parse_spec({"id": "culvert-110", "scene": "culvert-110"}))
        import_run(s, tmp_path / "store", runs[0], "culvert-110")
    names = {ix["name"] for ix in inspect(engine).get_indexes("track_entries")}
    assert "ix_track_entries_inspection_id" not in names
    engine.dispose()

    archive = init_archive(db_url)  # upgrades to head
    try:
        assert current_revision(archive.engine) == head_revision(archive.engine) == "0006"
        names = {ix["name"] for ix in inspect(archive.engine).get_indexes("track_entries")}
        assert {"ix_track_entries_inspection_id", "ix_track_entries_finding_id"} <= names
        names = {ix["name"] for ix in inspect(archive.engine).get_indexes("finding_reviews")}
        assert "ix_finding_reviews_metrics" in names
        with archive.session() as s:
            assert s.scalar(select(func.count()).select_from(m.TrackEntry)) == 8
            r = import_run(s, archive.store_root, runs[1], "culvert-110")
            assert r.inspection.seq == 1 and r.inspection.track_counts["grown"] == 1
    finally:
        archive.dispose()
