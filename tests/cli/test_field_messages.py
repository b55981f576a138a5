"""Run folders named from the scene, never a path; messages that keep their words through
Rich; missing extras named with the install command for a wheel and a checkout (issue 25)."""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from culvert_vision.app.launch import LaunchOptions, new_run_dir, run_name
from culvert_vision.cli.common import user_errors
from culvert_vision.cli.main import build_app
from culvert_vision.errors import MissingExtraError, require_extra
from culvert_vision.sim.scene import scene_path


@pytest.mark.parametrize(
    ("sim", "name"),
    [
        (None, "robot"),
        ("smoke", "smoke"),
        ("/path/to/my-culvert.yaml", "my-culvert"),
        ("path/to/my-culvert.yml", "my-culvert"),
        ("scenes/Culvert 110 [east].yaml", "Culvert-110-east"),
        ("../..", "scene"),
    ],
)
def test_a_run_name_is_never_a_path(sim: str | None, name: str) -> None:
    assert run_name(sim) == name
    assert "/" not in run_name(sim)


def test_a_run_folder_is_never_reused(tmp_path: Path) -> None:
    opts = LaunchOptions.of(sim="x/my-culvert.yaml", seed=3)
    dirs = [new_run_dir(tmp_path, opts) for _ in range(3)]
    assert len(set(dirs)) == 3 and all(d.is_dir() and d.parent == tmp_path for d in dirs)
    assert all(re.fullmatch(r"\d{8}-\d{6}-my-culvert-s3(-\d+)?", d.name) for d in dirs)


def test_inspect_a_scene_file_writes_its_folder_under_out(tmp_path: Path) -> None:
    scene = tmp_path / "path" / "to" / "my-culvert.yaml"
    scene.parent.mkdir(parents=True)
    shutil.copy(scene_path("smoke"), scene)
    out = tmp_path / "runs"
    argv = ["inspect", "--sim", str(scene), "--vlm", "sim-oracle", "--camera-scale", "0.2"]
    r = CliRunner().invoke(build_app(), [*argv, "--seed", "1", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    (run,) = list(out.iterdir())
    assert re.fullmatch(r"\d{8}-\d{6}-my-culvert-s1", run.name)
    assert (run / "findings.json").is_file()


def _app(exc: BaseException) -> typer.Typer:
    app = typer.Typer(pretty_exceptions_enable=False)

    @app.command()
    def go() -> None:
        with user_errors():
            raise exc

    return app


def test_an_error_keeps_its_brackets() -> None:
    res = CliRunner().invoke(_app(MissingExtraError("archive", "the archive", "alembic")), [])
    assert res.exit_code == 2
    text = " ".join(res.output.split())
    assert "the archive needs the [archive] extra (alembic is missing)" in text
    assert "pip install 'culvert-vision[archive]'" in text
    assert "pip install -e '.[archive]'" in text


def test_require_extra_names_the_first_missing_module(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)  # an import of it raises ImportError
    with pytest.raises(MissingExtraError, match=r"\[mcap\] extra \(foxglove is missing\)"):
        require_extra("mcap", "MCAP export", "json", "foxglove")
    require_extra("mcap", "MCAP export", "json")


@pytest.mark.parametrize(
    ("argv", "hidden", "extra"),
    [
        (["archive", "init"], "alembic", "archive"),
        (["archive", "serve"], "fastapi", "archive"),
        (["export", "mcap", "RUN"], "foxglove", "mcap"),
    ],
)
def test_a_command_without_its_extra_exits_2_naming_it(
    argv: list[str], hidden: str, extra: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, hidden, None)
    argv = [str(tmp_path) if a == "RUN" else a for a in argv]
    res = CliRunner().invoke(build_app(), argv)
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert f"[{extra}] extra" in text and f"pip install 'culvert-vision[{extra}]'" in text


def test_a_mission_that_fails_before_its_start_leaves_no_empty_folder(tmp_path: Path) -> None:
    r = CliRunner().invoke(
        build_app(),
        ["inspect", "--sim", "smoke", "--robot", "no-such-robot", "--out", str(tmp_path)],
    )
    assert r.exit_code == 2, r.output
    assert list(tmp_path.iterdir()) == []
