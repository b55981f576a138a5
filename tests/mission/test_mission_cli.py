"""``culvert-vision inspect``: new, replayed and resumed missions from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

pytest.importorskip("culvert_vision.sim.robot")

from culvert_vision.cli.main import build_app


def _only_run(out: Path) -> Path:
    (d,) = [p for p in out.iterdir() if p.is_dir()]
    return d


def test_inspect_then_replay_then_resume_refuses_a_finished_mission(tmp_path: Path) -> None:
    app = build_app()
    cli = CliRunner()
    base = ["inspect", "--sim", "smoke", "--vlm", "sim-oracle", "--camera-scale", "0.2", "--quiet"]
    r = cli.invoke(app, [*base, "--no-pipeline", "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    assert "simulated field time" in r.output and "run folder:" in r.output
    src = _only_run(tmp_path / "a")
    first = json.loads((src / "findings.json").read_text())
    assert first["summary"]["pipeline"] is False

    r = cli.invoke(app, ["inspect", "--replay", str(src), "--out", str(tmp_path / "b"), "--quiet"])
    assert r.exit_code == 0, r.output
    again = json.loads((_only_run(tmp_path / "b") / "findings.json").read_text())
    assert [(f["id"], f["label"]) for f in again["findings"]] == [
        (f["id"], f["label"]) for f in first["findings"]
    ]
    assert again["findings"][0]["provenance"]["proposal"]["backend"] == "replay"

    r = cli.invoke(app, ["inspect", "--resume", str(src), "--quiet"])
    assert r.exit_code == 2 and "complete" in r.output


def test_inspect_interrupted_by_a_fault_exits_3_and_resumes(tmp_path: Path) -> None:
    app = build_app()
    cli = CliRunner()
    r = cli.invoke(
        app,
        [
            "inspect",
            "--sim",
            "smoke",
            "--vlm",
            "sim-oracle",
            "--camera-scale",
            "0.2",
            "--quiet",
            "--sim-fault",
            "camera1:2",
            "--out",
            str(tmp_path),
        ],
    )
    assert r.exit_code == 3 and "--resume" in r.output, r.output
    d = _only_run(tmp_path)
    assert json.loads((d / "findings.json").read_text())["summary"]["status"] == "interrupted"
    r = cli.invoke(app, ["inspect", "--resume", str(d), "--quiet"])
    assert r.exit_code == 0, r.output
    assert json.loads((d / "findings.json").read_text())["summary"]["status"] == "completed"


def test_bad_options_are_one_clear_error(tmp_path: Path) -> None:
    app = build_app()
    r = CliRunner().invoke(app, ["inspect", "--vlm", "gpt-nope", "--out", str(tmp_path), "--quiet"])
    assert r.exit_code == 2 and "unknown VLM backend" in r.output
    r = CliRunner().invoke(
        app, ["inspect", "--sim-fault", "camera1", "--out", str(tmp_path), "--quiet"]
    )
    assert r.exit_code == 2 and "DEVICE:CALL" in r.output
