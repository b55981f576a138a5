"""CLI commands of the archive's web side: ``archive serve``, ``archive push``, ``archive user
add | list | disable`` and ``archive token add | list | revoke``. Secrets never travel on the
command line: passwords are prompted (or read from $CULVERT_VISION_ARCHIVE_PASSWORD), the push
token comes from $CULVERT_VISION_ARCHIVE_TOKEN, a new token is printed once."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from culvert_vision.cli.common import console, print_error, print_json, user_errors

DB_HELP = (
    "database URL: sqlite:///path/archive.db or postgresql+psycopg://user@host/db "
    "(default: $CULVERT_VISION_ARCHIVE_DB, else archive/archive.db)"
)
PASSWORD_ENV = "CULVERT_VISION_ARCHIVE_PASSWORD"


def _errors() -> tuple[type[BaseException], ...]:
    from culvert_vision.archive.errors import ArchiveError

    return (ArchiveError,)


def _need_web() -> None:
    from culvert_vision.errors import MissingExtraError, require_extra

    try:
        require_extra(
            "archive",
            "the archive's web side",
            "sqlalchemy",
            "fastapi",
            "uvicorn",
            "argon2",
            "httpx",
        )
    except MissingExtraError as exc:
        print_error(str(exc))
        raise typer.Exit(2) from None


def _list_rows(
    db: str | None,
    json_out: bool,
    rows: Callable[[Any], list[dict[str, Any]]],
    line: Callable[[dict[str, Any]], str],
) -> None:
    """Open the archive, read ``rows`` (the admin page's own listing, e.g.
    :func:`culvert_vision.archive.services.admin.list_users`) in a session and print them as JSON
    or one ``line`` each."""
    from culvert_vision.archive.db import open_archive

    with user_errors(*_errors()):
        a = open_archive(db)
    with a.session() as s:
        got = rows(s)
    if json_out:
        print_json(got)
        return
    for r in got:
        console().print(line(r))


def serve_cmd(
    db: str | None = typer.Option(None, "--db", help=DB_HELP),
    host: str = typer.Option("127.0.0.1", "--host", help="address to listen on"),
    port: int = typer.Option(8000, "--port", min=1, max=65535),
    insecure_cookie: bool = typer.Option(
        False,
        "--insecure-cookie",
        help="send the session cookie over plain http to other hosts than this one "
        "(only on a trusted network; put TLS in front instead)",
    ),
    upload_days: float = typer.Option(
        7.0,
        "--upload-days",
        min=0.0,
        help="sweep push uploads (partial files of a cut push) untouched for this many days",
    ),
    workers: int = typer.Option(
        1,
        "--workers",
        min=1,
        max=64,
        help="uvicorn worker processes (each opens the archive; the database keeps them "
        "consistent). Sign-in rate limits are counted per worker",
    ),
) -> None:
    """The web app: culverts, wall maps across inspections, live reports, reviews and
    reviewer metrics, CSV/JSON downloads, the JSON API under /api/, and push uploads."""
    _need_web()
    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.services.staging import Limits
    from culvert_vision.archive.web.app import WebConfig, serve

    with user_errors(*_errors()):
        a = open_archive(db)
    console().print(f"serving the archive on http://{host}:{port}/ (Ctrl-C stops)")
    cfg = WebConfig(
        secure_cookies=not insecure_cookie, limits=Limits(upload_max_age_s=upload_days * 86400.0)
    )
    serve(a, host, port, cfg, workers=workers)


def push_cmd(
    run_dir: Path = typer.Argument(..., help="the run folder to upload"),
    server: str = typer.Option(..., "--server", help="the archive's URL, e.g. http://host:8000"),
    culvert: str | None = typer.Option(
        None, "--culvert", help="the culvert's id in the archive (default: the run's scene)"
    ),
    json_out: bool = typer.Option(False, "--json"),
) -> None:
    """Upload a run folder after a mission: resumable (what arrived is not sent again) and
    verified by sha256; the server imports it. Token: $CULVERT_VISION_ARCHIVE_TOKEN."""
    _need_web()
    from culvert_vision.archive.push import push_run

    with user_errors(*_errors()):
        res = push_run(run_dir, server, None, culvert=culvert)
    if json_out:
        print_json(res.to_json())
        return
    done = "already in the archive" if not res.created else "imported"
    console().print(
        f"{res.mission_id}: {done} as inspection {res.inspection_id} of {res.culvert_id}; "
        f"sent {len(res.uploaded)} of {res.files} files ({res.bytes_sent / 1e6:.1f} MB), "
        f"{len(res.already_there)} were there already"
        + (f"; {len(res.resumed)} resumed mid-file" if res.resumed else "")
    )


def user_add_cmd(
    username: str = typer.Argument(...),
    role: str = typer.Option(..., "--role", help="admin, inspector or reviewer"),
    group: str | None = typer.Option(
        None, "--group", help="a reviewer's group for the metrics (e.g. NAE, SME)"
    ),
    name: str | None = typer.Option(None, "--name", help="display name"),
    db: str | None = typer.Option(None, "--db", help=DB_HELP),
) -> None:
    """Create an account. The password is asked for (twice), or read from
    $CULVERT_VISION_ARCHIVE_PASSWORD; never given on the command line."""
    _need_web()
    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.models import ROLES
    from culvert_vision.archive.services.accounts import check_password
    from culvert_vision.archive.services.admin import add_user
    from culvert_vision.config.inputs import check_choice

    with user_errors(*_errors()):
        check_choice(role, "--role", ROLES)  # before the password is asked for
    password = os.environ.get(PASSWORD_ENV)
    if not password:
        password = typer.prompt("password", hide_input=True, confirmation_prompt=True)
    with user_errors(*_errors()):
        check_password(password)
        a = open_archive(db)
        with a.session() as s:
            u = add_user(s, None, username, password, role, group=group, display_name=name)
            uname, urole = u.username, u.role
    console().print(f"user {uname} ({urole}) created")


def _user_line(r: dict[str, Any]) -> str:
    off = " (disabled)" if r["disabled"] else ""
    return f"{r['username']}\t{r['role']}\t{r['group'] or ''}{off}"


def user_list_cmd(
    db: str | None = typer.Option(None, "--db", help=DB_HELP),
    json_out: bool = typer.Option(False, "--json"),
) -> None:
    """The accounts (never their password hashes)."""
    _need_web()
    from culvert_vision.archive.services.admin import list_users

    _list_rows(db, json_out, list_users, _user_line)


def user_disable_cmd(
    username: str = typer.Argument(...),
    db: str | None = typer.Option(None, "--db", help=DB_HELP),
) -> None:
    """Disable an account and end its sessions (its reviews stay)."""
    _need_web()
    from sqlalchemy import select

    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.errors import ArchiveError
    from culvert_vision.archive.models import User
    from culvert_vision.archive.services.admin import set_disabled

    with user_errors(*_errors()):
        a = open_archive(db)
        with a.session() as s:
            u = s.scalar(select(User).where(User.username == username.strip().lower()))
            if u is None:
                raise ArchiveError(f"no user {username!r} (see `archive user list`)")
            set_disabled(s, None, u.id, True)  # its sessions end; audited as "cli"
    console().print(f"user {username} disabled")


def token_add_cmd(
    name: str = typer.Argument(..., help="the robot's name, e.g. spot-01"),
    db: str | None = typer.Option(None, "--db", help=DB_HELP),
) -> None:
    """A robot token for `archive push`, printed once: keep it in the robot's
    $CULVERT_VISION_ARCHIVE_TOKEN. The archive keeps only its hash."""
    _need_web()
    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.services.admin import add_token

    with user_errors(*_errors()):
        a = open_archive(db)
        with a.session() as s:
            row, secret = add_token(s, None, name)
            tid = row.id
    console().print(f"token {tid} for {name} (shown once, it cannot be read back):")
    typer.echo(secret)


def _token_line(r: dict[str, Any]) -> str:
    state = f"revoked {str(r['revoked_at'])[:16]}" if r["revoked_at"] else "live"
    return f"{r['id']}\t{r['name']}\t{r['prefix']}…\t{state}"


def token_list_cmd(
    db: str | None = typer.Option(None, "--db", help=DB_HELP),
    json_out: bool = typer.Option(False, "--json"),
) -> None:
    """The tokens: id, name, first characters, created, last used, revoked."""
    _need_web()
    from culvert_vision.archive.services.admin import list_tokens

    _list_rows(db, json_out, list_tokens, _token_line)


def token_revoke_cmd(
    token_id: int = typer.Argument(...),
    db: str | None = typer.Option(None, "--db", help=DB_HELP),
) -> None:
    """Revoke a token (the robot can no longer push with it)."""
    _need_web()
    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.errors import ArchiveError, NotFound
    from culvert_vision.archive.services.admin import revoke

    with user_errors(*_errors()):
        a = open_archive(db)
        with a.session() as s:
            try:
                revoke(s, None, token_id)
            except NotFound:
                raise ArchiveError(
                    f"no token with id {token_id} (list them with `archive token list`)"
                ) from None
    console().print(f"token {token_id} revoked")


def register(archive_app: typer.Typer) -> None:
    """Add the web side's commands to the ``archive`` group."""
    user_app = typer.Typer(help="Accounts of the web app (admin, inspector, reviewer).")
    token_app = typer.Typer(help="Robot tokens for `archive push` (they can only push).")
    archive_app.add_typer(user_app, name="user")
    archive_app.add_typer(token_app, name="token")
    archive_app.command("serve")(serve_cmd)
    archive_app.command("push")(push_cmd)
    user_app.command("add")(user_add_cmd)
    user_app.command("list")(user_list_cmd)
    user_app.command("disable")(user_disable_cmd)
    token_app.command("add")(token_add_cmd)
    token_app.command("list")(token_list_cmd)
    token_app.command("revoke")(token_revoke_cmd)
