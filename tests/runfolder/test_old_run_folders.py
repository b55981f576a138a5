"""Run folders written before the run-folder module (culvert-vision 0.1.0: the rig as a lossy
summary, no rig schema) still read: report, evaluation, history, and the journal's events.

``data/v0.1.0-smoke`` is a smoke mission (seed 3, sim-oracle, 1/4 resolution) written by
0.1.0, its JSON documents only (the images are left out to keep the repository small)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from culvert_vision.config.rig import load_rig
from culvert_vision.mission.controller import EVENT_TYPES, MissionConfig, replay_events
from culvert_vision.report.evaluation import evaluate_run
from culvert_vision.report.history_io import history_of_runs
from culvert_vision.report.render import write_report
from culvert_vision.runfolder import decode, read_journal, read_mission, read_run

OLD = Path(__file__).with_name("data") / "v0.1.0-smoke"


@pytest.fixture
def old_run(tmp_path: Path) -> Path:
    run = tmp_path / OLD.name
    shutil.copytree(OLD, run)
    return run


def test_the_rig_summary_reads_with_its_intrinsics_and_a_note(old_run: Path) -> None:
    run = read_run(old_run)
    assert len(run.findings.findings) == 5
    assert run.rig.camera1.width == 320 and run.rig.camera1.fx == 132.0  # as flown (1/4)
    assert run.rig.camera2.width == 612
    assert run.rig.t_G_C2 == load_rig().t_G_C2  # mounts were not recorded: the default's
    assert run.rig_note is not None and "mounts" in run.rig_note


def test_report_evaluation_and_history_of_an_old_run(old_run: Path) -> None:
    html = write_report(old_run).read_text()
    assert all(f'id="{f.anchor}"' in html for f in read_run(old_run).findings.findings)
    ev = evaluate_run(old_run)
    assert ev["recall"] > 0 and any("mounts" in n for n in ev["notes"])
    again = old_run.parent / "again"
    shutil.copytree(old_run, again)
    for name in ("findings.json", "mission.json"):
        doc = json.loads((again / name).read_text())
        doc["mission_id"] = "again"
        (again / name).write_text(json.dumps(doc))
    h = history_of_runs([old_run, again])
    assert all(t.entries[-1].status == "persisting" for t in h.tracks)


def test_the_old_journal_folds_to_the_finished_mission(old_run: Path) -> None:
    cfg = decode(MissionConfig, read_mission(old_run)["config"])
    events = read_journal(old_run / "journal.jsonl").events(EVENT_TYPES)
    state = replay_events(cfg, events)
    assert state.phase == "done" and len(state.primary_rois()) == 5
