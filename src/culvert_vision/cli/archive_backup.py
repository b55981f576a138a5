"""CLI commands of the archive's safekeeping: ``culvert-vision archive backup | restore |
check`` (``archive/backup.py``, ``archive/check.py``)."""

from __future__ import annotations

from pathlib import Path

import typer

from culvert_vision.cli.archive import DB_OPTION, JSON_OPTION, _errors, _need_extra
from culvert_vision.cli.common import console, print_json, user_errors


def backup_cmd(
    db: str | None = DB_OPTION,
    out: Path = typer.Option(..., "--out", help="backup folder (incremental when it holds one)"),
    link: bool = typer.Option(
        False,
        "--link",
        help="hard-link blobs instead of copying them where the filesystem allows (fast, but "
        "no protection against damage to the disk the store is on)",
    ),
    as_json: bool = JSON_OPTION,
) -> None:
    """A consistent snapshot of the database (SQLite's online backup; pg_dump for PostgreSQL)
    and the blobs it lists, with a manifest of sha256 sums. Into a folder that holds a backup,
    only blobs it lacks are copied."""
    _need_extra()
    from culvert_vision.archive.backup import backup_archive

    with user_errors(*_errors()):
        rep = backup_archive(db, out, link=link)
    if as_json:
        print_json(rep.to_json())
        return
    console().print(
        f"backed up to {rep.out} (schema {rep.revision}): {rep.blobs} blob(s), {rep.copied} "
        f"copied ({rep.bytes_copied / 1e6:.1f} MB), {rep.reused} already there, "
        f"{rep.seconds:.1f} s"
    )


def restore_cmd(
    folder: Path = typer.Argument(..., help="a folder `archive backup` wrote"),
    db: str | None = DB_OPTION,
    store: Path | None = typer.Option(
        None, "--store", help="the restored blob store (default: store/ beside a SQLite file)"
    ),
    as_json: bool = JSON_OPTION,
) -> None:
    """Restore a backup into an empty database and store: every blob and the database file
    are checked against the manifest first, and the restored archive is checked after."""
    _need_extra()
    from culvert_vision.archive.backup import restore_archive

    with user_errors(*_errors()):
        rep = restore_archive(folder, db, store)
    if as_json:
        print_json(rep.to_json())
    else:
        up = f", upgraded from {rep.upgraded_from}" if rep.upgraded_from else ""
        console().print(
            f"restored {rep.blobs} blob(s) into {rep.store} (schema {rep.revision}{up}); "
            f"archive check: {'consistent' if rep.check['ok'] else 'PROBLEMS'}"
        )
    if not rep.check["ok"]:
        _print_problems(rep.check["problems"])
        raise typer.Exit(2)


def check_cmd(
    db: str | None = DB_OPTION,
    blobs: bool = typer.Option(
        True, "--blobs/--no-blobs", help="read every listed blob back and check its sha256"
    ),
    as_json: bool = JSON_OPTION,
) -> None:
    """Is the archive whole? Every inspection complete, every listed blob present with its
    sha256, the review sums equal to a recount, tracks consistent with their entries.
    Exit 2 naming each problem."""
    _need_extra()
    from culvert_vision.archive.check import check_archive
    from culvert_vision.archive.db import open_archive

    with user_errors(*_errors()):
        a = open_archive(db)
        try:
            rep = check_archive(a, blobs=blobs)
        finally:
            a.dispose()
    if as_json:
        print_json(rep.to_json())
    else:
        counts = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in rep.counts.items())
        verdict = "consistent" if rep.ok else "PROBLEMS"
        console().print(f"archive check: {verdict} ({counts})")
        for n in rep.notes:
            console().print(f"[yellow]note:[/] {n}", markup=True)
    if not rep.ok:
        if not as_json:
            _print_problems(rep.problems)
        raise typer.Exit(2)


def _print_problems(problems: dict[str, list[str]]) -> None:
    from rich.markup import escape

    c = console()
    for check, items in problems.items():
        for p in items:
            c.print(f"[bold red]{escape(check)}:[/] {escape(p)}")


def register(archive_app: typer.Typer) -> None:
    archive_app.command("backup")(backup_cmd)
    archive_app.command("restore")(restore_cmd)
    archive_app.command("check")(check_cmd)
