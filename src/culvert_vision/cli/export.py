"""``culvert-vision export mcap RUN_DIR``: a run folder for other tools."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from culvert_vision.cli.common import console, print_json, user_errors, warn_if_damaged


def export_mcap(
    run_dir: Path = typer.Argument(..., help="run folder (runs/<mission-id>/)"),
    out: Path | None = typer.Option(None, "--out", help="MCAP file (default RUN_DIR/mission.mcap)"),
    force: bool = typer.Option(False, "--force", help="replace an existing output file"),
    json_out: bool = typer.Option(False, "--json", help="print the summary as JSON"),
) -> None:
    """Write the mission as MCAP with Foxglove schemas: frames, close-ups, poses as
    transforms, culvert, ROIs, viewpoints and findings as 3D scene entities, the journal as
    log messages. Open it in Foxglove; no ROS needed."""
    from culvert_vision.config.inputs import check_output_file
    from culvert_vision.export.mcap_run import ExportError, export_run, require_foxglove

    warn_if_damaged(run_dir)
    with user_errors(ExportError):
        if out is not None:
            check_output_file(out, "--out")
        require_foxglove()
        summary = export_run(run_dir, out, overwrite=force)
    if json_out:
        print_json(
            {
                "path": str(summary.path),
                "messages": summary.counts,
                "start_ns": summary.start_ns,
                "end_ns": summary.end_ns,
                "notes": summary.notes,
            }
        )
        return
    c = console()
    c.print(f"mcap: {summary.path}")
    for topic, n in sorted(summary.counts.items()):
        c.print(f"  {topic:<24} {n:>5} messages")
    span = (summary.end_ns - summary.start_ns) / 1e9
    c.print(f"  {span:.1f} s of mission time")
    for note in summary.notes:
        c.print(f"[yellow]note:[/] {escape(note)}")


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    export_app = typer.Typer(help="Export a run folder for other tools.", no_args_is_help=True)
    export_app.command("mcap")(export_mcap)
    app.add_typer(export_app, name="export")
