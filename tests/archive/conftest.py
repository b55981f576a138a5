"""Archive test fixtures: a database URL on SQLite and on a real PostgreSQL server.

PostgreSQL: ``$CULVERT_VISION_TEST_POSTGRES_URL`` when set (a role that may CREATE DATABASE),
else a throwaway cluster of the installed server (:class:`~culvert_vision.archive.testing.
TemporaryPostgres`: initdb into a temporary folder, a free 127.0.0.1 port, as the ``postgres``
user under root). Each test gets a database of its own. Where no server can be had, the
PostgreSQL variants skip and say why.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from culvert_vision.archive.testing import (
    PostgresUnavailable,
    TemporaryPostgres,
    temporary_database,
)

PG_ENV = "CULVERT_VISION_TEST_POSTGRES_URL"


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[TemporaryPostgres | None]:
    """This session's throwaway PostgreSQL (None with ``$CULVERT_VISION_TEST_POSTGRES_URL``);
    skips when none can be had."""
    if os.environ.get(PG_ENV):
        yield None
        return
    try:
        server = TemporaryPostgres()
        server.start()
    except PostgresUnavailable as exc:
        pytest.skip(f"PostgreSQL variants skipped: {exc} (or set ${PG_ENV})")
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="session")
def postgres_server(postgres_cluster: TemporaryPostgres | None) -> str:
    """URL of a PostgreSQL server's maintenance database (skips when none can be had)."""
    if postgres_cluster is None:
        return os.environ[PG_ENV]
    return f"postgresql+psycopg://postgres@127.0.0.1:{postgres_cluster.port}/postgres"


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty database, once on SQLite (a file) and once on PostgreSQL."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'archive.db'}"
        return
    server = request.getfixturevalue("postgres_server")
    with temporary_database(server) as url:
        yield url
