"""A real simulated mission and its report, end to end into the archive: every file the project
writes into a run folder passes the push server's allow-list (findings.geojson included), the
run is pushed over a socket to ``archive serve``'s app, and a damaged copy (its journal cut in
the middle) is refused by ``archive import`` and ``push`` with the recovery named, while the
intact copy is then imported."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner
from web_helpers import real_server

from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.push import TOKEN_ENV
from culvert_vision.archive.services.accounts import create_token
from culvert_vision.archive.services.staging import check_rel_path
from culvert_vision.archive.web.app import create_app
from culvert_vision.cli.main import build_app

CLI = CliRunner()


def _cli(*args: str) -> tuple[int, str]:
    r = CLI.invoke(build_app(), list(args))
    return r.exit_code, " ".join(r.output.split())  # rich wraps long lines


@pytest.fixture(scope="module")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short smoke mission (2 waypoints, small images) and its report, coded against a
    culvert description with a site so that findings.geojson is written."""
    out = tmp_path_factory.mktemp("real-run")
    code, text = _cli(
        "inspect", "--sim", "smoke", "--length", "4", "--camera-scale", "0.25",
        "--out", str(out), "--quiet", "--no-report",
    )  # fmt: skip
    assert code == 0, text
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    code, text = _cli("report", str(run), "--culvert", "condition-check")
    assert code == 0, text
    assert (run / "findings.geojson").is_file() and (run / "condition.json").is_file()
    return run


@pytest.fixture
def archive(tmp_path: Path) -> Iterator[tuple[Archive, str]]:
    a = init_archive(f"sqlite:///{tmp_path / 'archive.db'}")
    with a.session() as s:
        add_culvert(s, parse_spec({"id": "smoke-1", "name": "S", "length_m": 10.0,
                                   "diameter_m": 1.2}))  # fmt: skip
        _, token = create_token(s, "spot-01")
    yield a, token
    a.dispose()


def _cut_journal(run: Path, dest: Path) -> Path:
    """A copy of the run whose journal lost its second half mid-line (a copy cut short)."""
    cut = shutil.copytree(run, dest / run.name)
    data = (cut / "journal.jsonl").read_bytes()
    (cut / "journal.jsonl").write_bytes(data[: len(data) // 2 + 7])
    return cut


def test_every_file_of_a_real_run_is_allowed_by_the_push_server(real_run: Path) -> None:
    written = [
        (Path(d) / n).relative_to(real_run).as_posix()
        for d, _, names in os.walk(real_run)
        for n in names
    ]
    assert "findings.geojson" in written and "condition_elements.csv" in written
    for rel in written:
        assert check_rel_path(rel) == rel


def test_a_real_run_is_pushed_over_a_socket(
    archive: tuple[Archive, str], real_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    a, token = archive
    monkeypatch.setenv(TOKEN_ENV, token)
    run = shutil.copytree(real_run, tmp_path / real_run.name)
    cut = _cut_journal(real_run, tmp_path / "cut")
    with real_server(create_app(a)) as url:
        code, out = _cli("archive", "push", str(cut), "--server", url, "--culvert", "smoke-1")
        assert code == 2 and "ends mid-line" in out and "inspect --resume" in out
        code, out = _cli(
            "archive", "push", str(run), "--server", url.removeprefix("http://"),
            "--culvert", "smoke-1",
        )  # fmt: skip
        assert code == 2 and "with its scheme" in out
        r = CLI.invoke(
            build_app(),
            ["archive", "push", str(run), "--server", url, "--culvert", "smoke-1", "--json"],
        )
        assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["created"] and res["inspection_id"] == 1
    assert "findings.json" in res["uploaded"] and "journal.jsonl" in res["uploaded"]


def test_import_refuses_the_cut_journal_then_imports_the_intact_copy(
    real_run: Path, tmp_path: Path
) -> None:
    db = f"sqlite:///{tmp_path / 'a' / 'archive.db'}"
    assert _cli("archive", "init", "--db", db)[0] == 0
    spec = ("--name", "S", "--length", "10", "--diameter", "1.2", "--db", db)
    assert _cli("archive", "culvert", "add", "smoke-1", *spec)[0] == 0
    cut = _cut_journal(real_run, tmp_path / "cut")
    code, out = _cli("archive", "import", str(cut), "--culvert", "smoke-1", "--db", db)
    assert code == 2 and "Traceback" not in out
    assert "ends mid-line" in out and "no mission_end" in out and "inspect --resume" in out
    intact = shutil.copytree(real_run, tmp_path / "intact" / real_run.name)
    code, out = _cli("archive", "import", str(intact), "--culvert", "smoke-1", "--db", db)
    assert code == 0 and "imported:" in out, out


def test_resume_of_a_complete_run_without_its_findings_says_so(
    real_run: Path, tmp_path: Path
) -> None:
    run = Path(shutil.copytree(real_run, tmp_path / real_run.name))
    (run / "findings.json").unlink()
    code, out = _cli("inspect", "--resume", str(run), "--quiet")
    assert code == 2 and "findings.json is missing" in out and "Traceback" not in out
    assert not (run / "findings.json").exists()
