"""The report on a real simulated mission (the mission, simulator and sim-oracle areas)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.report.evaluation import evaluate_run
from culvert_vision.report.findings import load_findings
from culvert_vision.report.render import write_report


def oracle_mission(out: Path, scene: str) -> Path:
    """A perfect-oracle mission on ``scene`` at a quarter of the cameras' resolution."""
    args = ["inspect", "--sim", scene, "--vlm", "sim-oracle", "--out", str(out), "--quiet"]
    res = CliRunner().invoke(build_app(), [*args, "--camera-scale", "0.25", "--no-report"])
    assert res.exit_code == 0, res.output[-600:]
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    return run


@pytest.fixture(scope="module")
def mission_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return oracle_mission(tmp_path_factory.mktemp("mission"), "smoke")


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


@pytest.mark.slow
def test_perfect_oracle_mission_recovers_all_of_culvert_110(tmp_path: Path) -> None:
    # The paper's culvert: both wall materials, the junction, and debris and ice on the
    # standing water (placed by the water plane, not by the ray's hit on the submerged wall).
    ev = evaluate_run(oracle_mission(tmp_path, "culvert-110"))
    assert ev["defects"] == 13
    assert ev["recall"] == 1.0 and ev["precision"] == 1.0, (
        ev["missed_defects"],
        ev["false_alarm_ids"],
    )
    assert ev["localisation_error_m"]["median"] < 0.5
