"""Helpers of the web app's tests: an archive with two inspections of culvert-110 and one
small run with a hostile rationale, accounts of every role, a signed-in client over the ASGI
app, and the real server on a free 127.0.0.1 port (uvicorn in a thread)."""

from __future__ import annotations

import contextlib
import re
import secrets
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from archive_runs import culvert_110_series
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.importer import import_run
from culvert_vision.archive.services.accounts import create_token, create_user
from synthetic_runs import HOSTILE_RATIONALE, write_synthetic_run

PASSWORDS = {
    "admin": "admin-password-1",
    "insp": "inspector-password",
    "rev1": "reviewer-one-pass",
    "rev2": "reviewer-two-pass",
    "sme1": "reviewer-sme-pass",
}
ROLES = {
    "admin": ("admin", None),
    "insp": ("inspector", None),
    "rev1": ("reviewer", "NAE"),
    "rev2": ("reviewer", "NAE"),
    "sme1": ("reviewer", "SME"),
}


@dataclass
class WebArchive:
    archive: Archive
    runs: list[Path]
    hostile_run: Path
    robot_token: str
    url: str


def hostile_run(root: Path) -> Path:
    """A small run whose first finding's rationale is markup and script."""
    return write_synthetic_run(
        root / "hostile-run",
        seed=11,
        n_defects=3,
        length_m=12.0,
        rationale_override={0: HOSTILE_RATIONALE},
        frame_size=(320, 180),
        closeup_size=(306, 256),
    )


def make_runs(root: Path) -> tuple[list[Path], Path]:
    runs, _ = culvert_110_series(root / "c110", n=2)
    return runs, hostile_run(root)


def build_archive(db_url: str, store: Path, runs: list[Path], hostile: Path) -> WebArchive:
    """A fresh archive: culvert-110 with two inspections, culvert 'synthetic' with the hostile
    run, every account of :data:`ROLES` and one robot token."""
    a = init_archive(db_url, store)
    with a.session() as s:
        add_culvert(s, parse_spec({"id": "culvert-110", "scene": "culvert-110"}))
        add_culvert(
            s,
            parse_spec(
                {"id": "synthetic", "name": "Synthetic", "length_m": 12.0, "diameter_m": 1.2}
            ),
        )
        for r in runs:
            import_run(s, a.store_root, r, "culvert-110")
        import_run(s, a.store_root, hostile, "synthetic")
        for name, (role, group) in ROLES.items():
            create_user(s, name, PASSWORDS[name], role, group=group)
        _, token = create_token(s, "spot-01")
    return WebArchive(a, runs, hostile, token, db_url)


@contextlib.contextmanager
def postgres_db(server_url: str) -> Iterator[str]:
    """A new empty database on a PostgreSQL server, dropped afterwards."""
    name = "cv_web_" + secrets.token_hex(6)
    admin = create_engine(server_url, isolation_level="AUTOCOMMIT", pool_pre_ping=True)
    quoted = admin.dialect.identifier_preparer.quote(name)  # DDL takes no parameters
    try:
        with admin.connect() as c:
            c.execute(text("CREATE DATABASE " + quoted))
        yield make_url(server_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as c:
            c.execute(text("DROP DATABASE IF EXISTS " + quoted + " WITH (FORCE)"))
        admin.dispose()


def csrf_of(html: str) -> str:
    m = re.search(r'name="csrf_token" value="([^"]+)"', html)
    assert m, "no CSRF token in the page"
    return m.group(1)


def sign_in(client: Any, username: str, password: str | None = None) -> Any:
    """Sign ``client`` in through the login form (its CSRF cookie and field); returns it."""
    page = client.get("/login")
    r = client.post(
        "/login",
        data={
            "username": username,
            "password": password or PASSWORDS[username],
            "csrf_token": csrf_of(page.text),
            "next": "/",
        },
        follow_redirects=False,
    )
    assert r.status_code == 303, r.text[:300]
    return client


def client_for(app: Any, username: str | None = None) -> Any:
    from fastapi.testclient import TestClient

    # https: the session cookie is Secure (and __Host-), so the client must speak https
    c = TestClient(app, base_url="https://testserver")
    return sign_in(c, username) if username else c


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def real_server(app: Any) -> Iterator[str]:
    """The app served by uvicorn on 127.0.0.1 (a thread), its base URL; stopped after."""
    import uvicorn

    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="off")
    )
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline or not t.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        t.join(timeout=10)
