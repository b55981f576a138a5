"""A custom rig flies through ``inspect``; ``report``, ``evaluate`` and ``history`` read back
exactly that rig (not the shipped default's mounts), and the field time follows its speed."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.config.rig import default_rig_path, load_rig
from culvert_vision.report.evaluation import evaluate, evaluate_run, load_truth
from culvert_vision.report.history_io import history_of_runs, read_history_run
from culvert_vision.runfolder import Entry, load_findings, read_journal, read_run, rig_of_run

SPEED_M_S = 0.17  # the default rig walks at 0.3 m/s
CAMERA2_MOUNT_M = [0.09, -0.015, 0.025]  # the default: [0.06, 0, 0]


def custom_rig_file(tmp_path: Path) -> Path:
    cfg = yaml.safe_load(default_rig_path().read_text())
    cfg["name"] = "custom-test-rig"
    cfg["base"]["axial_speed_m_s"] = SPEED_M_S
    cfg["camera2"]["position_m"] = CAMERA2_MOUNT_M
    cfg["camera2"].update(fx=1700.0, fy=1700.0)  # a shorter lens than the Blackfly's 8 mm
    cfg["gimbal"]["settle_s"] = 2.0
    path = tmp_path / "custom-rig.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.fixture(scope="module")
def custom_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("custom-rig")
    rig_file = custom_rig_file(tmp)
    res = CliRunner().invoke(
        build_app(),
        [
            "inspect", "--sim", "smoke", "--vlm", "sim-oracle", "--rig", str(rig_file),
            "--camera-scale", "0.25", "--quiet", "--out", str(tmp / "runs"),
        ],
    )  # fmt: skip
    assert res.exit_code == 0, res.output[-800:]
    (run,) = [p for p in (tmp / "runs").iterdir() if p.is_dir()]
    return run


@pytest.mark.slow
def test_the_run_folder_records_exactly_the_rig_that_flew(custom_run: Path) -> None:
    rig, note = rig_of_run(custom_run)
    assert note is None
    assert rig.name == "custom-test-rig" and rig.base_speed_m_s == SPEED_M_S
    assert rig.t_G_C2 == tuple(CAMERA2_MOUNT_M) and rig.settle_s == 2.0
    # the rig flown is the file's rig at a quarter of the resolution (intrinsics scaled)
    assert rig.camera2.width == load_rig().camera2.width // 4
    assert rig.camera2.fx == pytest.approx(1700.0 / 4)
    # every close-up's recorded pose is this rig's at the recorded pan, tilt and x
    for e in read_journal(custom_run / "journal.jsonl").of_type("capture"):
        c = e["event"]["capture"]
        T = rig.T_S_C2(c["pan_rad"], c["tilt_rad"], c["x_m"])
        np.testing.assert_allclose(T, np.asarray(c["T_S_C2"]), atol=1e-9)


@pytest.mark.slow
def test_field_time_follows_the_custom_speed(custom_run: Path) -> None:
    entries = read_journal(custom_run / "journal.jsonl").entries
    assert {e["type"] for e in entries} <= {t.value for t in Entry}  # one name for each kind
    xs = [
        float(e["event"][k]["x_m"])
        for e in entries
        for k in ("frame", "capture")
        if e.get("type") in ("observation", "capture") and k in (e.get("event") or {})
    ]
    travel = sum(abs(b - a) for a, b in itertools.pairwise(xs))
    sim_time = load_findings(custom_run).summary.sim_time_s
    assert travel > 5.0 and sim_time is not None
    # walking at 0.17 m/s takes longer than the default rig's 0.3 m/s could explain
    assert sim_time >= travel / SPEED_M_S > travel / 0.3


@pytest.mark.slow
def test_report_evaluate_and_history_read_back_that_rig(custom_run: Path) -> None:
    rig, _ = rig_of_run(custom_run)
    run = read_run(custom_run)
    assert run.rig == rig and run.rig_note is None
    html = (custom_run / "report.html").read_text()
    assert "default rig" not in html
    # evaluate: the figures are those of the flown rig, and differ from the default rig's
    ev = evaluate_run(custom_run)
    assert not any("rig" in n for n in ev.get("notes", []))
    findings, truth = load_findings(custom_run), load_truth(custom_run)

    def geometric(q: dict) -> dict:  # close-up quality from the rig (without image truth)
        return {k: v for k, v in q.items() if k != "truth"}

    flown = geometric(evaluate(findings, truth, rig)["closeup_quality"])
    assert geometric(ev["closeup_quality"]) == flown
    assert geometric(evaluate(findings, truth, load_rig())["closeup_quality"]) != flown
    res = CliRunner().invoke(build_app(), ["evaluate", str(custom_run), "--json"])
    assert res.exit_code == 0, res.output
    cli = json.loads(res.stdout)["closeup_quality"]
    assert geometric(cli) == json.loads(json.dumps(flown))
    # history: every close-up is seen through the flown camera-2
    rec = read_history_run(custom_run)
    closeups = [v for v in rec.views if v.kind == "closeup"]
    assert closeups and all(v.camera == rig.camera2 for v in closeups)
    assert not any("rig" in n for n in rec.notes)
    again = custom_run.parent / "again"
    shutil.copytree(custom_run, again)
    for name in ("findings.json", "mission.json"):  # a second inspection of the same culvert
        doc = json.loads((again / name).read_text())
        doc["mission_id"] = "again"
        (again / name).write_text(json.dumps(doc))
    h = history_of_runs([custom_run, again])
    assert not any("rig" in n for n in h.notes)
