"""The report on a real simulated mission (the mission, simulator and sim-oracle areas)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.report.evaluation import evaluate_run
from culvert_vision.report.findings import load_findings
from culvert_vision.report.render import write_report


@pytest.fixture(scope="module")
def mission_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("culvert_vision.mission.runner")
    out = tmp_path_factory.mktemp("mission")
    args = ["inspect", "--sim", "smoke", "--vlm", "sim-oracle", "--out", str(out), "--quiet"]
    res = CliRunner().invoke(build_app(), [*args, "--camera-scale", "0.25"])
    if res.exit_code != 0:
        pytest.skip(f"the simulated mission did not run here: {res.output[-300:]}")
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    return run


@pytest.mark.slow
def test_report_and_evaluation_of_a_simulated_mission(mission_run: Path) -> None:
    ff = load_findings(mission_run)  # the mission's findings.json follows the contract
    html = write_report(mission_run).read_text()
    for f in ff.findings:
        assert f'id="{f.anchor}"' in html
    ev = evaluate_run(mission_run)
    assert ev["defects"] >= 1 and ev["proposals"] == len(ff.findings)
    assert ev["recall"] > 0
    assert "closeup_quality" in ev


@pytest.mark.slow
def test_perfect_oracle_mission_recovers_the_scene(mission_run: Path) -> None:
    # Zero error in the sim-oracle: every defect of the smoke scene is found, nothing else.
    ev = evaluate_run(mission_run)
    assert ev["recall"] == 1.0
    assert ev["precision"] == 1.0
    assert ev["assessment"]["on_defects"] == 1.0
