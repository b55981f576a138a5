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
