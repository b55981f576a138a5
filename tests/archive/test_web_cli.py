"""The web side's CLI: accounts and robot tokens. Passwords come from a prompt or the
environment, never the command line; a token is printed once and only its hash is kept."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from culvert_vision.archive import models as m
from culvert_vision.archive.db import init_archive, open_archive
from culvert_vision.archive.services.accounts import authenticate, sha256_hex, token_of_secret
from culvert_vision.cli.archive_web import PASSWORD_ENV
from culvert_vision.cli.main import build_app


@pytest.fixture
def db(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'archive.db'}"
    init_archive(url).dispose()
    return url


def test_first_admin_and_a_reviewer(db: str, monkeypatch: pytest.MonkeyPatch) -> None:
    cli, run = build_app(), CliRunner()
    monkeypatch.setenv(PASSWORD_ENV, "a-long-admin-password")
    res = run.invoke(cli, ["archive", "user", "add", "Alice", "--role", "admin", "--db", db])
    assert res.exit_code == 0, res.output
    monkeypatch.delenv(PASSWORD_ENV)
    res = run.invoke(
        cli,
        ["archive", "user", "add", "bob", "--role", "reviewer", "--group", "NAE", "--db", db],
        input="reviewer-password\nreviewer-password\n",
    )
    assert res.exit_code == 0, res.output
    assert "reviewer-password" not in res.output
    for bad, why in (
        (["carol", "--role", "boss"], "role 'boss'"),
        (["alice", "--role", "admin"], "exists already"),
    ):
        monkeypatch.setenv(PASSWORD_ENV, "another-long-password")
        res = run.invoke(cli, ["archive", "user", "add", *bad, "--db", db])
        assert res.exit_code == 2 and why in res.output
    monkeypatch.setenv(PASSWORD_ENV, "short")
    res = run.invoke(cli, ["archive", "user", "add", "dave", "--role", "inspector", "--db", db])
    assert res.exit_code == 2 and "too short" in res.output
    listed = run.invoke(cli, ["archive", "user", "list", "--db", db, "--json"])
    assert '"alice"' in listed.output and '"NAE"' in listed.output and "argon2" not in listed.output
    a = open_archive(db)
    with a.session() as s:
        assert authenticate(s, "alice", "a-long-admin-password") is not None
        assert authenticate(s, "bob", "wrong-password!") is None
    res = run.invoke(cli, ["archive", "user", "disable", "bob", "--db", db])
    assert res.exit_code == 0
    with a.session() as s:
        assert authenticate(s, "bob", "reviewer-password") is None
    # the only admin is not disabled, not even from the server's command line
    res = run.invoke(cli, ["archive", "user", "disable", "alice", "--db", db])
    assert res.exit_code == 2 and "last enabled admin" in res.output
    with a.session() as s:  # the command line's changes are in the audit log too
        log = [(e.actor_name, e.action, e.target) for e in s.scalars(select(m.AuditEntry))]
    assert log == [
        ("cli", "user.create", "user:alice"),
        ("cli", "user.create", "user:bob"),
        ("cli", "user.disable", "user:bob"),
    ]
    a.dispose()


def test_token_is_shown_once_and_kept_as_a_hash(db: str) -> None:
    cli, run = build_app(), CliRunner()
    res = run.invoke(cli, ["archive", "token", "add", "spot-01", "--db", db])
    assert res.exit_code == 0, res.output
    secret = re.search(r"cvr_[A-Za-z0-9_-]{40,}", res.output)
    assert secret
    listed = run.invoke(cli, ["archive", "token", "list", "--db", db])
    assert secret.group(0) not in listed.output and "spot-01" in listed.output
    a = open_archive(db)
    with a.session() as s:
        row = s.scalar(select(m.ApiToken))
        assert row is not None and row.token_hash == sha256_hex(secret.group(0))
        assert token_of_secret(s, secret.group(0)) is not None
        tid = row.id
    assert run.invoke(cli, ["archive", "token", "revoke", str(tid), "--db", db]).exit_code == 0
    with a.session() as s:
        assert token_of_secret(s, secret.group(0)) is None
    a.dispose()


def test_archive_serve_starts_and_guards_its_pages(db: str) -> None:
    import os
    import subprocess
    import sys
    import time

    import httpx
    from web_helpers import free_port

    port = free_port()
    exe = Path(sys.executable).with_name("culvert-vision")
    proc = subprocess.Popen(
        [str(exe), "archive", "serve", "--db", db, "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env={**os.environ, "NO_COLOR": "1"},
    )
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                r = httpx.get(url + "/login", timeout=2)
                break
            except httpx.TransportError:
                assert proc.poll() is None, proc.stdout.read().decode() if proc.stdout else ""
                assert time.monotonic() < deadline, "archive serve did not start"
                time.sleep(0.2)
        assert r.status_code == 200 and 'name="csrf_token"' in r.text
        assert httpx.get(url + "/api/culverts").status_code == 401
        assert httpx.get(url + "/", follow_redirects=False).status_code == 303
    finally:
        proc.terminate()
        proc.wait(timeout=15)


def test_serve_refuses_a_missing_archive(tmp_path: Path) -> None:
    res = CliRunner().invoke(
        build_app(), ["archive", "serve", "--db", f"sqlite:///{tmp_path / 'none.db'}"]
    )
    assert res.exit_code == 2 and "archive init" in res.output


def test_serve_gives_a_busy_worker_a_minute_and_idle_connections_longer_than_clients_keep_them(
    db: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """uvicorn's supervisor kills a worker that misses its 5 s ping; on a saturated machine a
    busy worker missed it (the load benchmark: three killed in 60 s, their requests cut)."""
    import httpx
    import uvicorn

    from culvert_vision.archive.db import DB_ENV
    from culvert_vision.archive.web.app import (
        CONFIG_ENV,
        KEEP_ALIVE_S,
        WORKER_HEALTHCHECK_S,
        serve,
    )

    got: dict[str, object] = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: got.update(kw, app=app))
    monkeypatch.setenv(DB_ENV, "unset")  # serve sets both for its workers; restored after
    monkeypatch.setenv(CONFIG_ENV, "{}")
    serve(open_archive(db), "127.0.0.1", 1, workers=2)
    assert got["workers"] == 2 and got["factory"] is True
    assert got["timeout_worker_healthcheck"] == WORKER_HEALTHCHECK_S >= 30
    # idle connections outlive the clients' own expiry (httpx: 5 s), so they close them first
    assert got["timeout_keep_alive"] == KEEP_ALIVE_S > httpx.Limits().keepalive_expiry
