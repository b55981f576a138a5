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
from culvert_vision.archive.web.auth import authenticate, sha256_hex, token_of_secret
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
