"""Entry point of the ``culvert-vision`` console script."""

from __future__ import annotations

import typer

from culvert_vision import __version__
from culvert_vision.cli import (
    archive,
    export,
    images,
    mission,
    plan,
    report,
    rig,
    ros2,
    sim,
    spot,
    vlm,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"culvert-vision {__version__}")
        raise typer.Exit()


def build_app() -> typer.Typer:
    app = typer.Typer(
        name="culvert-vision",
        help="Language-in-the-loop robotic inspection of culverts.",
        no_args_is_help=True,
        pretty_exceptions_enable=False,
        add_completion=False,
    )

    @app.callback()
    def _root(
        version: bool = typer.Option(False, "--version", callback=_version, is_eager=True),
    ) -> None:
        """Language-in-the-loop robotic inspection of culverts (see README)."""

    for area in (rig, plan, sim, vlm, mission, report, images, export, ros2, spot, archive):
        area.register(app)
    return app


def main() -> None:
    build_app()()


if __name__ == "__main__":
    main()
