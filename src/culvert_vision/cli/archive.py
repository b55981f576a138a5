"""CLI commands of the archive: ``culvert-vision archive init | upgrade | culvert add | culvert
list | import | inspections | gc``; backup, restore and check are added by
``cli/archive_backup.py``, the web app's commands (serve, push, users, tokens) by
``cli/archive_web.py``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.markup import escape

from culvert_vision.cli.common import console, print_error, print_json, user_errors

DB_HELP = (
    "database URL: sqlite:///path/archive.db or postgresql+psycopg://user@host/db "
    "(default: $CULVERT_VISION_ARCHIVE_DB, else archive/archive.db)"
)

DB_OPTION: Any = typer.Option(None, "--db", help=DB_HELP)
JSON_OPTION: Any = typer.Option(False, "--json")


def _errors() -> tuple[type[BaseException], ...]:
    try:
        from culvert_vision.archive.errors import ArchiveError
    except ModuleNotFoundError:  # pragma: no cover - the package is ours, always there
        return ()
    return (ArchiveError,)


def _need_extra() -> None:
    from culvert_vision.errors import MissingExtraError, require_extra

    try:
        require_extra("archive", "the archive", "sqlalchemy", "alembic")
    except MissingExtraError as exc:
        print_error(str(exc))
        raise typer.Exit(2) from None


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def init_cmd(
    db: str | None = DB_OPTION,
    store: Path | None = typer.Option(
        None, "--store", help="blob store folder (default: store/ beside a SQLite file)"
    ),
) -> None:
    """Create an archive (or bring an existing one to the current schema)."""
    _need_extra()
    from culvert_vision.archive.db import current_revision, init_archive

    with user_errors(*_errors()):
        a = init_archive(db, store)
    rev = current_revision(a.engine)
    console().print(
        f"archive at {a.engine.url.render_as_string(hide_password=True)} "
        f"(schema {rev}), store {a.store_root}"
    )
    a.dispose()


def upgrade_cmd(db: str | None = DB_OPTION) -> None:
    """Migrate an existing archive's schema to this version (back it up first)."""
    _need_extra()
    from culvert_vision.archive.db import (
        current_revision,
        make_engine,
        resolve_url,
        upgrade,
    )

    with user_errors(*_errors()):
        engine = make_engine(resolve_url(db))
        before = current_revision(engine)
        upgrade(engine)
    console().print(f"schema {before} -> {current_revision(engine)}")
    engine.dispose()


def culvert_add(
    culvert_id: str | None = typer.Argument(None, help="culvert id, e.g. culvert-110"),
    name: str = typer.Option("", "--name"),
    length: float | None = typer.Option(None, "--length", help="length, m"),
    diameter: float | None = typer.Option(None, "--diameter", help="diameter, m"),
    scene: str | None = typer.Option(
        None, "--scene", help="take length, diameter and materials from this scene"
    ),
    material: list[str] = typer.Option(
        [], "--section", help="a material section START:END:MATERIAL (metres), repeatable"
    ),
    owner: str | None = typer.Option(None, "--owner"),
    asset_id: str | None = typer.Option(None, "--asset-id", help="the owner's asset id"),
    inlet: str | None = typer.Option(None, "--inlet", help="entrance portal LAT,LON (deg)"),
    outlet: str | None = typer.Option(None, "--outlet", help="exit portal LAT,LON (deg)"),
    azimuth: float | None = typer.Option(
        None, "--azimuth", help="bearing of +x (entrance to exit), deg from north"
    ),
    from_yaml: Path | None = typer.Option(
        None, "--from-yaml", help="culverts from a YAML list or a scene file"
    ),
    update: bool = typer.Option(False, "--update", help="change a registered culvert"),
    db: str | None = DB_OPTION,
) -> None:
    """Register a culvert (or several from --from-yaml)."""
    _need_extra()
    from culvert_vision.archive.culverts import add_culvert, parse_spec, specs_from_yaml
    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.errors import ArchiveError

    with user_errors(*_errors()):
        if from_yaml is not None:
            specs = specs_from_yaml(from_yaml)
        else:
            if culvert_id is None:
                raise ArchiveError("give a culvert id (or --from-yaml FILE)")
            data: dict[str, Any] = {
                "id": culvert_id,
                "name": name,
                "length_m": length,
                "diameter_m": diameter,
                "scene": scene,
                "owner": owner,
                "asset_id": asset_id,
                "azimuth_deg": azimuth,
                "sections": [_section(s) for s in material],
            }
            for key, text in (("inlet", inlet), ("outlet", outlet)):
                if text is not None:
                    data[key] = _latlon(text, key)
            specs = [parse_spec(data, "culvert")]
        a = open_archive(db)
        with a.session() as s:
            done = [(sp.id, add_culvert(s, sp, update=update)) for sp in specs]
    for cid, what in done:
        console().print(f"{cid}: {what}")


def culvert_list(
    db: str | None = DB_OPTION,
    as_json: bool = JSON_OPTION,
) -> None:
    """The registered culverts with their inspection counts."""
    _need_extra()
    from sqlalchemy import func, select

    from culvert_vision.archive import models as m
    from culvert_vision.archive.db import open_archive

    with user_errors(*_errors()):
        a = open_archive(db)
        with a.session() as s:
            rows = s.execute(
                select(m.Culvert, func.count(m.Inspection.id))
                .outerjoin(m.Inspection, m.Inspection.culvert_id == m.Culvert.id)
                .group_by(m.Culvert.id)
                .order_by(m.Culvert.id)
            ).all()
            out = [
                {
                    "id": c.id,
                    "name": c.name,
                    "asset_id": c.asset_id,
                    "length_m": c.length_m,
                    "diameter_m": c.diameter_m,
                    "sections": [
                        {"x_m": [x.x_start_m, x.x_end_m], "material": x.material}
                        for x in c.sections
                    ],
                    "inspections": n,
                }
                for c, n in rows
            ]
    if as_json:
        print_json(out)
        return
    for c in out:
        console().print(
            f"{c['id']}  {c['name']}  {c['length_m']:g} m x {c['diameter_m']:g} m  "
            f"{c['inspections']} inspection(s)"
        )


def import_cmd(
    run_dir: Path = typer.Argument(..., help="run folder (runs/<mission-id>/)"),
    culvert: str = typer.Option(..., "--culvert", help="the registered culvert it inspected"),
    db: str | None = DB_OPTION,
    as_json: bool = JSON_OPTION,
) -> None:
    """Import a run folder as an inspection (the same run twice is one inspection; a run
    changed since its import is refused)."""
    _need_extra()
    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.importer import import_run

    with user_errors(*_errors()):
        a = open_archive(db)
        with a.session() as s:
            r = import_run(s, a.store_root, run_dir, culvert)
            insp = r.inspection
            out: dict[str, Any] = {
                "inspection": insp.id,
                "culvert": insp.culvert_id,
                "mission_id": insp.mission_id,
                "created": r.created,
                "seq": insp.seq,
                "findings": insp.n_findings,
                "tracks": dict(insp.track_counts),
                "offset_m": insp.offset_m,
                "run_bytes": insp.run_bytes,
                "store_bytes_added": insp.store_bytes_added,
                "notes": r.notes,
            }
    if as_json:
        print_json(out)
        return
    c = console()
    verb = "imported" if r.created else "already imported"
    c.print(
        f"{verb}: {out['mission_id']} as inspection {out['inspection']} of "
        f"{out['culvert']} (#{out['seq'] + 1})"
    )
    if r.created:
        counts = ", ".join(f"{k} {v}" for k, v in out["tracks"].items() if v)
        c.print(f"findings {out['findings']} · tracks: {counts or 'none'}")
        c.print(
            f"run folder {_mb(out['run_bytes'])}, added to the store "
            f"{_mb(out['store_bytes_added'])}"
        )
    for n in r.notes:
        c.print(f"[yellow]note:[/] {escape(n)}")


def gc_cmd(
    db: str | None = DB_OPTION,
    grace_hours: float = typer.Option(
        24.0,
        "--grace-hours",
        min=0.0,
        help="keep unlisted blobs younger than this (an import may be writing them now)",
    ),
    upload_days: float = typer.Option(
        7.0, "--upload-days", min=0.0, help="remove push uploads untouched for this long"
    ),
    dry_run: bool = typer.Option(False, "--dry-run", help="list what would go, remove nothing"),
    verify: bool = typer.Option(
        True, "--verify/--no-verify", help="read every listed blob back and check its hash"
    ),
    as_json: bool = JSON_OPTION,
) -> None:
    """Sweep the blob store: remove blobs no inspection lists (older than the grace period)
    and stale push uploads, and check every listed blob's hash. A listed blob is never
    removed; a missing or damaged one is reported (exit 2)."""
    _need_extra()
    from culvert_vision.archive.db import open_archive
    from culvert_vision.archive.gc import collect

    with user_errors(*_errors()):
        a = open_archive(db)
        rep = collect(
            a, grace_hours=grace_hours, upload_days=upload_days, dry_run=dry_run, verify=verify
        )
    if as_json:
        print_json(rep.to_json())
    else:
        c = console()
        verb = "would remove" if dry_run else "removed"
        for rel in rep.unlisted_files:
            c.print(f"{verb} unlisted {rel}")
        for rel in rep.unreferenced_blobs:
            c.print(f"{verb} unreferenced {rel}")
        for rel in rep.stale_uploads:
            c.print(f"{verb} stale upload {rel}")
        c.print(
            f"{verb} {len(rep.unlisted_files) + len(rep.unreferenced_blobs)} blob file(s), "
            f"{_mb(rep.bytes_freed)}, and {len(rep.stale_uploads)} upload(s); kept "
            f"{rep.kept_young} younger than {grace_hours:g} h"
            + (f"; checked {rep.checked} listed blob(s)" if verify else "")
        )
    if not rep.ok:
        bad = [f"{p}: missing" for p in rep.missing] + rep.damaged
        print_error(
            f"{len(bad)} listed blob(s) missing or damaged "
            f"({'; '.join(bad[:5])}{' …' if len(bad) > 5 else ''}): restore the store "
            f"{a.store_root} from a backup"
        )
        raise typer.Exit(2)


def build_archive_app() -> typer.Typer:
    app = typer.Typer(
        help="The inspection archive: culverts, inspections, defect tracks (SQLite/PostgreSQL).",
        no_args_is_help=True,
    )
    culvert_app = typer.Typer(help="Register and list culverts.", no_args_is_help=True)
    app.add_typer(culvert_app, name="culvert")
    app.command("init")(init_cmd)
    app.command("upgrade")(upgrade_cmd)
    culvert_app.command("add")(culvert_add)
    culvert_app.command("list")(culvert_list)
    app.command("import")(import_cmd)
    app.command("gc")(gc_cmd)
    _register_backup(app)
    _register_web(app)
    return app


def _section(text: str) -> dict[str, Any]:
    from culvert_vision.archive.errors import ArchiveError

    parts = text.split(":", 2)
    try:
        if len(parts) != 3:
            raise ValueError
        return {"x_m": [float(parts[0]), float(parts[1])], "material": parts[2]}
    except ValueError:
        raise ArchiveError(
            f"--section {text!r}: give start and end (m) and the material, joined by colons, "
            "e.g. 0:14:corrugated_metal"
        ) from None


def _latlon(text: str, key: str) -> dict[str, float]:
    from culvert_vision.archive.errors import ArchiveError

    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise ArchiveError(
            f"--{key} {text!r}: write LAT,LON in degrees, e.g. 43.19,-78.57"
        ) from None
    return {"lat_deg": lat, "lon_deg": lon}


def _register_backup(app: typer.Typer) -> None:
    """backup, restore, check: ``cli/archive_backup.py``."""
    from culvert_vision.cli import archive_backup

    archive_backup.register(app)


def _register_web(app: typer.Typer) -> None:
    """The web app's commands (serve, push, users, tokens): ``cli/archive_web.py``."""
    from culvert_vision.cli import archive_web

    archive_web.register(app)


def register(app: typer.Typer) -> None:
    """Add ``archive`` and its subcommands to the app."""
    app.add_typer(build_archive_app(), name="archive")
