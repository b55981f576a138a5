"""Test doubles of the archive that users may script against: a throwaway PostgreSQL server.

:class:`TemporaryPostgres` runs a private cluster of the installed PostgreSQL (Debian's
``/usr/lib/postgresql/*/bin``, else ``pg_config --bindir``): initdb into a temporary folder,
started on a free 127.0.0.1 port with fsync off (a killed server loses no acknowledged commit,
a crashed machine may), as the ``postgres`` user when run as root (the server refuses root),
stopped and deleted on exit::

    with TemporaryPostgres() as server:       # postgresql+psycopg://postgres@127.0.0.1:PORT/postgres
        with temporary_database(server) as url:
            archive = init_archive(url, store_dir)

``TemporaryPostgres(root=DIR)`` keeps the cluster in ``DIR`` instead: created on the first
start, started again from there later, stopped but not deleted (a benchmark that resumes).

For tests and benchmarks only: trust authentication, no durability across a machine crash.

:func:`archive_server` runs ``culvert-vision archive serve`` in a process of its own on
127.0.0.1 (``--workers N`` and other options passed on) and yields it once it answers.
"""

from __future__ import annotations

import contextlib
import glob
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType


class PostgresUnavailable(RuntimeError):
    """No PostgreSQL server can be started here; the message says why and what to install."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def postgres_bindir() -> Path | None:
    """The newest installed PostgreSQL's bin folder (with initdb and pg_ctl), or None."""
    dirs = glob.glob("/usr/lib/postgresql/*/bin")
    dirs.sort(key=lambda d: int(Path(d).parent.name) if Path(d).parent.name.isdigit() else 0)
    for d in reversed(dirs):
        if Path(d, "initdb").is_file() and Path(d, "pg_ctl").is_file():
            return Path(d)
    pg_config = shutil.which("pg_config")
    if pg_config:
        out = subprocess.run([pg_config, "--bindir"], capture_output=True, text=True, check=False)
        bindir = Path(out.stdout.strip())
        if (bindir / "initdb").is_file():
            return bindir
    return None


class TemporaryPostgres:
    """A throwaway PostgreSQL cluster (see the module docstring). ``start()`` returns the URL
    of its ``postgres`` database; ``stop()`` ends it and deletes its files (those of a cluster
    kept in ``root`` stay there)."""

    def __init__(self, bindir: Path | None = None, root: Path | None = None) -> None:
        found = bindir or postgres_bindir()
        if found is None:
            raise PostgresUnavailable(
                "PostgreSQL is not installed (apt-get install postgresql): no initdb found in "
                "/usr/lib/postgresql/*/bin or via pg_config"
            )
        self.bindir = found
        self.as_user: list[str] = []
        self.uid = self.gid = -1
        if os.geteuid() == 0:
            import pwd

            if shutil.which("runuser") is None:
                raise PostgresUnavailable("running as root and no runuser to start postgres as")
            try:
                pw = pwd.getpwnam("postgres")
            except KeyError as exc:
                raise PostgresUnavailable(
                    "running as root and no 'postgres' user to run the server as"
                ) from exc
            self.as_user = ["runuser", "-u", "postgres", "--"]
            self.uid, self.gid = pw.pw_uid, pw.pw_gid
        self.root: Path | None = None
        self.keep_root = Path(root).resolve() if root is not None else None
        self.port = 0

    def _run(self, *args: str) -> None:
        out = subprocess.run(
            [*self.as_user, *args], capture_output=True, text=True, timeout=120, check=False
        )
        if out.returncode != 0:
            raise PostgresUnavailable(
                f"{Path(args[0]).name} failed: {(out.stderr or out.stdout).strip()[-800:]}"
            )

    def start(self) -> str:
        if self.keep_root is not None:
            self.keep_root.mkdir(parents=True, exist_ok=True)
            self.root = self.keep_root
        else:
            self.root = Path(tempfile.mkdtemp(prefix="cv-pg-"))
        if self.as_user:
            os.chown(self.root, self.uid, self.gid)
        data = self.root / "data"
        self.port = free_port()
        try:
            if not (data / "PG_VERSION").is_file():
                self._run(
                    str(self.bindir / "initdb"),
                    *("-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8"),
                    "--no-sync",
                )
            opts = (
                f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.root} "
                # fsync off: what a killed server wrote stays in the OS's page cache, so only a
                # machine crash could lose it. Synchronous commit stays on: with it off, a
                # commit is acknowledged before its WAL leaves shared memory, and a crash-like
                # restart (restart(), -m immediate) silently loses the last acknowledged
                # transactions (a test's freshly created tables: 'relation "blobs" does not
                # exist'). With fsync off, waiting for that write costs next to nothing.
                "-c fsync=off -c full_page_writes=off"
            )
            self._run(
                str(self.bindir / "pg_ctl"),
                *("-D", str(data), "-o", opts, "-l", str(self.root / "log"), "-w", "-t", "60"),
                "start",
            )
        except (PostgresUnavailable, subprocess.TimeoutExpired) as exc:
            self.stop()
            raise PostgresUnavailable(f"cannot start a throwaway PostgreSQL: {exc}") from exc
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def restart(self, mode: str = "immediate") -> None:
        """Stop the server (``immediate``: as a crash, recovered at start) and start it again
        on the same port; every open connection is cut."""
        assert self.root is not None, "start() first"
        self._run(
            str(self.bindir / "pg_ctl"),
            *("-D", str(self.root / "data"), "-m", mode, "-w", "-t", "60"),
            *("-l", str(self.root / "log")),  # else the server holds our pipe open
            "restart",
        )

    def stop(self) -> None:
        if self.root is None:
            return
        with contextlib.suppress(PostgresUnavailable, subprocess.TimeoutExpired, OSError):
            self._run(
                str(self.bindir / "pg_ctl"), "-D", str(self.root / "data"), "-m", "fast", "stop"
            )
        if self.root != self.keep_root:
            shutil.rmtree(self.root, ignore_errors=True)
        self.root = None

    def __enter__(self) -> str:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


@contextlib.contextmanager
def temporary_database(server_url: str) -> Iterator[str]:
    """A new empty database on a PostgreSQL server (a role that may CREATE DATABASE), dropped
    afterwards; yields its URL."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    name = "cv_test_" + secrets.token_hex(6)
    admin = create_engine(server_url, isolation_level="AUTOCOMMIT", pool_pre_ping=True)
    quoted = admin.dialect.identifier_preparer.quote(name)  # DDL takes no bound parameters
    try:
        with admin.connect() as c:
            c.execute(text("CREATE DATABASE " + quoted))
        yield make_url(server_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as c:
            c.execute(text("DROP DATABASE IF EXISTS " + quoted + " WITH (FORCE)"))
        admin.dispose()


@contextlib.contextmanager
def archive_server(
    db: str, port: int, *extra: str, log: Path | None = None, start_s: float = 60.0
) -> Iterator[subprocess.Popen[bytes]]:
    """``archive serve --db DB --port PORT EXTRA...`` in a process of its own, yielded once
    ``/login`` answers; stopped (SIGTERM: uvicorn's supervisor stops its workers, then SIGKILL)
    after, if still alive. ``log``: the server's output goes there (else nowhere)."""
    import httpx

    out = open(log, "ab") if log is not None else subprocess.DEVNULL  # noqa: SIM115
    cmd = [sys.executable, "-c", "from culvert_vision.cli.main import main; main()"]
    proc = subprocess.Popen(
        [*cmd, "archive", "serve", "--db", db, "--port", str(port), *extra],
        stdout=out,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + start_s
        while True:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/login", timeout=1.0).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"archive serve did not start (exit {proc.poll()})")
            time.sleep(0.05)
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
        proc.wait(timeout=10)
        if log is not None:
            out.close()  # type: ignore[union-attr]
