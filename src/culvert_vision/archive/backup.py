"""``culvert-vision archive backup`` and ``archive restore``: a consistent copy of an archive
(its database and the blobs it lists) that restores into an empty database and store.

A backup folder::

    DIR/backup.json          the manifest (schema ``culvert-vision/archive-backup/1``)
    DIR/database.sqlite      SQLite's online backup of the database, or
    DIR/database.pgdump      ``pg_dump --format=custom`` of a PostgreSQL database
    DIR/store/blobs/..       every blob the snapshot lists, as the store keeps it

**Consistent**: the blobs copied are the ones the database snapshot lists, read in the same
snapshot (SQLite: from the backup copy itself; PostgreSQL: a repeatable-read transaction whose
snapshot ``pg_dump --snapshot`` shares). Blobs are immutable and content-addressed, and ``gc``
never removes a listed blob, so every file the snapshot needs is in the store while it is
copied; a listed blob missing from the store stops the backup, naming it.

**Incremental**: a second backup into the same folder takes a new database snapshot and copies
only the blobs the previous manifest does not already hold with the same sha256; the manifest
keeps every run's counts in ``history``.

**Restore** refuses a target database that holds tables and a store folder that holds files,
checks every blob's sha256 and the database file's against the manifest before it writes
anything, refuses a snapshot newer than this code's schema (and upgrades an older one), points
the restored archive at its new store, and ends with ``archive check``.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import shutil
import sqlite3
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, inspect, select, text, update
from sqlalchemy.engine import URL

from culvert_vision.archive import models as m
from culvert_vision.archive.db import (
    STORE_KEY,
    Archive,
    current_revision,
    default_store,
    head_revision,
    make_engine,
    make_sessions,
    open_archive,
    resolve_url,
    upgrade,
)
from culvert_vision.archive.errors import ArchiveError

SCHEMA = "culvert-vision/archive-backup/1"
MANIFEST = "backup.json"
SQLITE_FILE = "database.sqlite"
PG_FILE = "database.pgdump"
STORE_DIR = "store"
_CHUNK = 1 << 20


@dataclass
class BackupReport:
    """What one backup run did."""

    out: Path
    revision: str
    blobs: int
    copied: int
    reused: int
    bytes_copied: int
    seconds: float

    def to_json(self) -> dict[str, Any]:
        return {**self.__dict__, "out": str(self.out)}


@dataclass
class RestoreReport:
    """What a restore did, and the restored archive's ``archive check``."""

    revision: str
    upgraded_from: str | None
    blobs: int
    store: Path
    check: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {**self.__dict__, "store": str(self.store)}


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _copy_verified(src: Path, dst: Path, *, link: bool = False) -> str:
    """Copy ``src`` to ``dst`` (a temporary name, then renamed: a crash leaves no half file)
    and return the sha256 of what was written; with ``link``, a hard link where the
    filesystem allows one."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp-{os.getpid()}")
    if link:
        try:
            os.link(src, tmp)
            os.replace(tmp, dst)
            return _sha256_file(dst)
        except OSError:
            tmp.unlink(missing_ok=True)  # another filesystem: copy instead
    h = hashlib.sha256()
    with src.open("rb") as fi, tmp.open("wb") as fo:
        while chunk := fi.read(_CHUNK):
            h.update(chunk)
            fo.write(chunk)
        fo.flush()
        os.fsync(fo.fileno())
    os.replace(tmp, dst)
    return h.hexdigest()


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def read_manifest(folder: Path) -> dict[str, Any]:
    """The manifest of a backup folder (ArchiveError naming what is wrong with it)."""
    path = folder / MANIFEST
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ArchiveError(f"{folder} is not an archive backup (no {MANIFEST})") from None
    except (OSError, ValueError) as exc:
        raise ArchiveError(f"{path}: not readable as a backup manifest ({exc})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ArchiveError(f"{path}: not a {SCHEMA} manifest")
    return doc


# -- PostgreSQL tools ---------------------------------------------------------------------------
def pg_tool(name: str) -> str:
    """The newest installed ``pg_dump`` / ``pg_restore`` (Debian keeps them per version under
    /usr/lib/postgresql), else the one on PATH."""
    found = sorted(
        glob.glob(f"/usr/lib/postgresql/*/bin/{name}"),
        key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0,
    )
    tool = found[-1] if found else shutil.which(name)
    if tool is None:
        raise ArchiveError(
            f"a PostgreSQL backup needs {name} (Debian: apt-get install postgresql-client)"
        )
    return tool


def _libpq(url: URL) -> tuple[list[str], dict[str, str]]:
    """``pg_dump``-style connection arguments for ``url`` and the environment with its
    password (never on a command line)."""
    args = ["--dbname", str(url.database or "")]
    if url.host:
        args += ["--host", url.host]
    if url.port:
        args += ["--port", str(url.port)]
    if url.username:
        args += ["--username", url.username]
    host = url.query.get("host")
    if isinstance(host, str):
        args += ["--host", host]
    env = dict(os.environ)
    if url.password is not None:
        env["PGPASSWORD"] = str(url.password)
    return args, env


def _run(cmd: list[str], env: dict[str, str], what: str) -> None:
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        err = (res.stderr or res.stdout).strip().splitlines()
        raise ArchiveError(f"{what} failed: {err[-1] if err else f'exit {res.returncode}'}")


# -- backup ---------------------------------------------------------------------------------------
def _listed(conn: Any) -> list[tuple[str, str]]:
    """(sha256, stored path) of every blob row."""
    return [(str(a), str(b)) for a, b in conn.execute(select(m.Blob.sha256, m.Blob.stored_path))]


def _snapshot(archive: Archive, out: Path) -> tuple[str, list[tuple[str, str]]]:
    """Write the database snapshot into ``out``; returns (its file name, [(sha256,
    stored_path)] of every blob that snapshot lists)."""
    url = archive.engine.url
    if url.get_backend_name() == "sqlite":
        tmp = out / f".{SQLITE_FILE}.tmp-{os.getpid()}"
        tmp.unlink(missing_ok=True)
        src = sqlite3.connect(str(url.database))
        dst = sqlite3.connect(str(tmp))
        try:
            src.backup(dst)  # SQLite's online backup API: a consistent copy under writers
        finally:
            dst.close()
            src.close()
        snap = make_engine(f"sqlite:///{tmp}")
        try:
            with snap.connect() as conn:
                blobs = _listed(conn)
        finally:
            snap.dispose()
        os.replace(tmp, out / SQLITE_FILE)
        return SQLITE_FILE, blobs
    tmp = out / f".{PG_FILE}.tmp-{os.getpid()}"
    # pg_dump reads the very snapshot this transaction lists the blobs in (it stays valid
    # while the transaction is open)
    with (
        archive.engine.connect().execution_options(isolation_level="REPEATABLE READ") as conn,
        conn.begin(),
    ):
        snapshot_id = conn.execute(text("SELECT pg_export_snapshot()")).scalar_one()
        blobs = _listed(conn)
        args, env = _libpq(url)
        cmd = [pg_tool("pg_dump"), *args, "--format=custom", "--no-owner", "--no-privileges"]
        _run([*cmd, f"--snapshot={snapshot_id}", "--file", str(tmp)], env, "pg_dump")
    os.replace(tmp, out / PG_FILE)
    return PG_FILE, blobs


def backup_archive(db: str | None, out: Path, *, link: bool = False) -> BackupReport:
    """Back the archive at ``db`` up into ``out`` (module docstring); incremental when ``out``
    already holds a backup."""
    t0 = time.monotonic()
    archive = open_archive(db)
    out.mkdir(parents=True, exist_ok=True)
    previous: dict[str, Any] = read_manifest(out) if (out / MANIFEST).exists() else {}
    have: dict[str, dict[str, Any]] = previous.get("blobs", {})
    try:
        revision = current_revision(archive.engine) or ""
        db_file, listed = _snapshot(archive, out)
        blobs, copied, reused, nbytes = _copy_blobs(archive.store_root, out, listed, have, link)
    finally:
        archive.dispose()
    history = [
        *previous.get("history", []),
        {"at": time.time(), "copied": copied, "reused": reused},
    ]
    _write_json(
        out / MANIFEST,
        {
            "schema": SCHEMA,
            "created_at": time.time(),
            "backend": archive.engine.url.get_backend_name(),
            "revision": revision,
            "database": db_file,
            "database_sha256": _sha256_file(out / db_file),
            "blobs": blobs,
            "history": history,
        },
    )
    return BackupReport(out, revision, len(blobs), copied, reused, nbytes, time.monotonic() - t0)


def _copy_blobs(
    store_root: Path,
    out: Path,
    listed: list[tuple[str, str]],
    have: dict[str, dict[str, Any]],
    link: bool,
) -> tuple[dict[str, dict[str, Any]], int, int, int]:
    """Copy the listed blobs not already in the backup; returns (manifest entries, copied,
    reused, bytes copied)."""
    missing = [rel for _, rel in listed if not (store_root / rel).is_file()]
    if missing:
        raise ArchiveError(
            f"{len(missing)} blob(s) the database lists are not in the store {store_root} "
            f"(e.g. {missing[0]}): run `culvert-vision archive check` and restore them first"
        )
    entries: dict[str, dict[str, Any]] = {}
    copied = reused = nbytes = 0
    for blob_sha, rel in sorted(listed, key=lambda t: t[1]):
        src, dst = store_root / rel, out / STORE_DIR / rel
        size = src.stat().st_size
        old = have.get(rel)
        if old is not None and dst.is_file() and dst.stat().st_size == old["bytes"] == size:
            entries[rel] = old
            reused += 1
            continue
        entries[rel] = {
            "blob": blob_sha,
            "sha256": _copy_verified(src, dst, link=link),
            "bytes": size,
        }
        copied += 1
        nbytes += size
    return entries, copied, reused, nbytes


# -- restore --------------------------------------------------------------------------------------
def _verify_backup(folder: Path, doc: dict[str, Any]) -> None:
    """Every file of the backup against its manifest sha256, before anything is written."""
    bad = []
    db_file = folder / str(doc.get("database"))
    if not db_file.is_file() or _sha256_file(db_file) != doc.get("database_sha256"):
        bad.append(f"{db_file.name}: missing or not the file the manifest names")
    for rel, e in sorted(doc.get("blobs", {}).items()):
        p = folder / STORE_DIR / rel
        if not p.is_file():
            bad.append(f"{STORE_DIR}/{rel}: missing")
        elif _sha256_file(p) != e["sha256"]:
            bad.append(f"{STORE_DIR}/{rel}: damaged (sha256 differs from the manifest)")
    if bad:
        raise ArchiveError(
            f"the backup {folder} is incomplete or damaged: {len(bad)} file(s), e.g. "
            f"{'; '.join(bad[:3])}; restore from another backup"
        )


def _refuse_non_empty(engine: Engine, store: Path) -> None:
    tables = inspect(engine).get_table_names()
    if tables:
        raise ArchiveError(
            f"{engine.url.render_as_string(hide_password=True)} already holds tables "
            f"({', '.join(sorted(tables)[:4])}...): restore into an empty database"
        )
    if store.exists() and any(store.iterdir()):
        raise ArchiveError(f"the store folder {store} is not empty: restore into an empty one")


def _known_revision(engine: Engine, revision: str) -> bool:
    from alembic.script import ScriptDirectory

    from culvert_vision.archive.db import migrations_config

    scripts = ScriptDirectory.from_config(migrations_config(engine))
    return any(s.revision == revision for s in scripts.walk_revisions())


def restore_archive(folder: Path, db: str | None, store: Path | None = None) -> RestoreReport:
    """Restore the backup in ``folder`` into the empty database ``db`` and store ``store``
    (default: beside a SQLite file; required for PostgreSQL)."""
    from culvert_vision.archive.check import check_archive

    doc = read_manifest(folder)
    url = resolve_url(db)
    backend = url.get_backend_name()
    if backend != doc.get("backend"):
        raise ArchiveError(
            f"the backup is of a {doc.get('backend')} archive; restore it into a "
            f"{doc.get('backend')} database (--db), not {backend}"
        )
    root = store.resolve() if store is not None else default_store(url)
    if root is None:
        raise ArchiveError("a PostgreSQL archive needs --store DIR for the restored blobs")
    engine = make_engine(url, create_dir=True)
    try:
        revision = str(doc.get("revision"))
        if not _known_revision(engine, revision):
            raise ArchiveError(
                f"the backup's schema revision {revision} is newer than this culvert-vision's "
                f"({head_revision(engine)}): restore it with the version that made it"
            )
        _refuse_non_empty(engine, root)
        _verify_backup(folder, doc)
        _restore_database(folder / str(doc["database"]), url, engine)
        for rel, e in sorted(doc["blobs"].items()):
            if _copy_verified(folder / STORE_DIR / rel, root / rel) != e["sha256"]:
                raise ArchiveError(f"{rel}: the copy into {root} differs from the backup")
        upgraded = None
        if current_revision(engine) != head_revision(engine):
            upgraded = current_revision(engine)
            upgrade(engine)
        with make_sessions(engine)() as s, s.begin():
            s.execute(
                update(m.ArchiveSetting)
                .where(m.ArchiveSetting.key == STORE_KEY)
                .values(value=str(root))
            )
        archive = Archive(engine, make_sessions(engine), root)
        rep = check_archive(archive)
    finally:
        engine.dispose()
    return RestoreReport(
        revision=revision,
        upgraded_from=upgraded,
        blobs=len(doc["blobs"]),
        store=root,
        check=rep.to_json(),
    )


def _restore_database(snapshot: Path, url: URL, engine: Engine) -> None:
    if url.get_backend_name() == "sqlite":
        target = Path(str(url.database))
        engine.dispose()  # nothing may hold the (empty) file while it is replaced
        with tempfile.NamedTemporaryFile(dir=target.parent, delete=False) as f:
            tmp = Path(f.name)
        shutil.copyfile(snapshot, tmp)
        os.replace(tmp, target)
        return
    args, env = _libpq(url)
    cmd = [pg_tool("pg_restore"), *args, "--no-owner", "--no-privileges", "--exit-on-error"]
    _run([*cmd, "--single-transaction", str(snapshot)], env, "pg_restore")
