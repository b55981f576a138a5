"""Opening an archive: the database URL, the engine, Alembic migrations run from the package
(no alembic.ini), and where the blob store lives.

SQLite is the default (one file, ``archive/archive.db`` with the store in ``archive/store/``);
a team uses PostgreSQL (``postgresql+psycopg://user@host/db``), with the store on a disk the
server and the importers share (``--store DIR`` at ``init``; it is remembered in the database).
The same models and migrations serve both.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, inspect, select
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, NoSuchModuleError
from sqlalchemy.orm import Session, sessionmaker

from culvert_vision.archive import models as m
from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.models import ArchiveSetting
from culvert_vision.errors import MissingExtraError

DB_ENV = "CULVERT_VISION_ARCHIVE_DB"
DEFAULT_DB = "sqlite:///archive/archive.db"
STORE_KEY = "store_path"


def resolve_url(db: str | None) -> URL:
    """The database URL: ``db``, else $CULVERT_VISION_ARCHIVE_DB, else ``archive/archive.db``.
    A bare path is taken as a SQLite file."""
    text = db or os.environ.get(DB_ENV) or DEFAULT_DB
    if "://" not in text:
        text = "sqlite:///" + text
    try:
        url = make_url(text)
    except ArgumentError as exc:
        raise ArchiveError(
            f"--db {text!r} is not a database URL; use sqlite:///path/archive.db or "
            "postgresql+psycopg://user@host/dbname"
        ) from exc
    if url.get_backend_name() not in ("sqlite", "postgresql"):
        raise ArchiveError(
            f"--db {url.render_as_string(hide_password=True)}: the archive runs on SQLite or "
            "PostgreSQL (postgresql+psycopg://...)"
        )
    if url.drivername == "postgresql":  # psycopg 3, the driver the [archive] extra brings
        url = url.set(drivername="postgresql+psycopg")
    return url


SQLITE_BEGIN = {"IMMEDIATE": "BEGIN IMMEDIATE", "DEFERRED": "BEGIN DEFERRED"}


def _sqlite_connect(dbapi_conn: Any, _record: Any) -> None:
    # We emit BEGIN ourselves (below), so pysqlite must not.
    dbapi_conn.isolation_level = None
    cur = dbapi_conn.cursor()
    # Foreign keys are off by default in SQLite; WAL lets readers go on during a write.
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.close()


def _sqlite_begin(conn: Any) -> None:
    """Transactions take SQLite's write lock at BEGIN (waiting up to the busy timeout): a
    deferred one that reads, then writes after another writer committed, fails at once with
    'database is locked' instead of waiting. ``execution_options(sqlite_begin="DEFERRED")``
    gives read-only work a transaction that never waits for writers."""
    mode = conn.get_execution_options().get("sqlite_begin", "IMMEDIATE")
    conn.exec_driver_sql(SQLITE_BEGIN[mode])


def make_engine(url: URL | str, *, create_dir: bool = False) -> Engine:
    """An engine for the archive database (SQLite gets foreign keys, WAL and a busy timeout)."""
    url = make_url(url) if isinstance(url, str) else url
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        parent = Path(url.database).parent
        if create_dir:
            from culvert_vision.config.inputs import check_output_dir

            check_output_dir(parent, "--db")  # not under a file
            parent.mkdir(parents=True, exist_ok=True)
        elif not Path(url.database).is_file():
            raise ArchiveError(
                f"no archive at {url.database}: create it with `culvert-vision archive init "
                f"--db {url.render_as_string(hide_password=True)}`"
            )
    try:
        # pre-ping: a pooled connection a restarted or dropped server left is replaced
        # before use, not failed on
        engine = create_engine(url, future=True, pool_pre_ping=url.get_backend_name() != "sqlite")
    except NoSuchModuleError as exc:
        raise ArchiveError(f"database driver missing for {url.drivername}: {exc}") from exc
    if url.get_backend_name() == "sqlite":
        event.listen(engine, "connect", _sqlite_connect)
        event.listen(engine, "begin", _sqlite_begin)
    return engine


def migrations_config(engine: Engine) -> Any:
    """An Alembic config pointing at the migrations shipped in this package."""
    try:
        from alembic.config import Config
    except ModuleNotFoundError as exc:
        raise MissingExtraError("archive", "the archive", exc.name) from exc
    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).parent / "migrations"))
    cfg.attributes["engine"] = engine
    return cfg


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Migrate the database to ``revision`` (default: the newest), from empty or any earlier one."""
    from alembic import command

    command.upgrade(migrations_config(engine), revision)


def downgrade(engine: Engine, revision: str) -> None:
    """Migrate the database back to ``revision`` (what its newer revisions added is dropped)."""
    from alembic import command

    command.downgrade(migrations_config(engine), revision)


def current_revision(engine: Engine) -> str | None:
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def head_revision(engine: Engine) -> str | None:
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(migrations_config(engine)).get_current_head()


def check_schema(engine: Engine) -> None:
    """Refuse a database that is not an archive, or one older than this code's migrations."""
    if not inspect(engine).has_table("alembic_version"):
        raise ArchiveError(
            f"{engine.url.render_as_string(hide_password=True)} is not an archive (no schema): "
            "run `culvert-vision archive init --db URL`"
        )
    cur, head = current_revision(engine), head_revision(engine)
    if cur != head:
        raise ArchiveError(
            f"the archive's schema is at revision {cur}, this culvert-vision expects {head}: "
            "run `culvert-vision archive upgrade --db URL` (back up the database first)"
        )


def default_store(url: URL) -> Path | None:
    """The store beside a SQLite file (``store/`` in its folder); None for a server."""
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        return Path(url.database).resolve().parent / "store"
    return None


#: What an imported inspection may still change: its place among the culvert's inspections
#: and the tracking results, which an older run imported later recomputes.
INSPECTION_DERIVED = frozenset({"seq", "offset_m", "offset", "track_counts", "notes"})
IMMUTABLE = (m.Finding, m.InspectionFile, m.Frame, m.Closeup, m.Blob)


def refuse_changes_to_imported(session: Session, _ctx: Any, _instances: Any) -> None:
    """``before_flush`` guard: an imported inspection's record (its findings, files, images,
    blobs and own columns) is never updated in place; only its tracking results are."""
    for obj in session.dirty:
        if isinstance(obj, IMMUTABLE) and session.is_modified(obj, include_collections=False):
            raise ArchiveError(
                f"{type(obj).__name__} rows of an imported inspection are immutable; import "
                "a new run instead of changing one"
            )
        if isinstance(obj, m.Inspection):
            state = inspect(obj)
            changed = {
                a.key
                for a in state.attrs
                if a.key not in INSPECTION_DERIVED
                and a.history.has_changes()
                and a.key in state.mapper.column_attrs
            }
            if changed:
                raise ArchiveError(
                    f"inspection {obj.id} is immutable once imported (tried to change "
                    f"{', '.join(sorted(changed))})"
                )


def make_sessions(engine: Engine) -> sessionmaker[Session]:
    """The archive's session factory, with the immutability guard."""
    sessions = sessionmaker(engine, expire_on_commit=False)
    event.listen(sessions, "before_flush", refuse_changes_to_imported)
    return sessions


@dataclass
class Archive:
    """An open archive: its engine, session factory and blob store root."""

    engine: Engine
    sessions: sessionmaker[Session]
    store_root: Path

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A session that commits on success and rolls back on any error."""
        with self.sessions() as s, s.begin():
            yield s

    def dispose(self) -> None:
        self.engine.dispose()


def init_archive(db: str | None = None, store: str | Path | None = None) -> Archive:
    """Create (or upgrade) an archive and remember its store location; idempotent."""
    url = resolve_url(db)
    engine = make_engine(url, create_dir=True)
    upgrade(engine)
    sessions = make_sessions(engine)
    with sessions() as s, s.begin():
        row = s.get(ArchiveSetting, STORE_KEY)
        if store is not None:
            root = Path(store).resolve()
        elif row is not None:
            root = Path(row.value)
        else:
            d = default_store(url)
            if d is None:
                raise ArchiveError(
                    "a PostgreSQL archive needs --store DIR: the folder (shared by the importers "
                    "and the web server) where images and run files are kept"
                )
            root = d
        if row is None:
            s.add(ArchiveSetting(key=STORE_KEY, value=str(root)))
        elif row.value != str(root):
            raise ArchiveError(
                f"this archive keeps its store at {row.value}; not moving it to {root} "
                "(move the folder and update archive_settings.store_path yourself)"
            )
    root.mkdir(parents=True, exist_ok=True)
    return Archive(engine, sessions, root)


def open_archive(db: str | None = None) -> Archive:
    """Open an existing archive at the current schema (else a clear error naming the fix)."""
    url = resolve_url(db)
    engine = make_engine(url)
    check_schema(engine)
    sessions = make_sessions(engine)
    with sessions() as s:
        value = s.scalar(select(ArchiveSetting.value).where(ArchiveSetting.key == STORE_KEY))
    if value is None:
        raise ArchiveError("the archive has no store location: run `culvert-vision archive init`")
    return Archive(engine, sessions, Path(value))
