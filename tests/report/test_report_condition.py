"""Runs written before the condition coding (no v2 fields, no culvert sections in truth.json, no
site) still load, report and export: kinds come from the keyword map, the report carries a
condition section, findings.csv keeps one row per finding with the PACP columns added."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

from culvert_vision.condition.run import assess_run
from culvert_vision.report.render import write_report


def test_an_older_run_folder_reports_and_exports(noisy_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "old"
    shutil.copytree(noisy_run, run)
    truth = json.loads((run / "truth.json").read_text())
    truth.pop("sections", None)
    truth.pop("site", None)
    (run / "truth.json").write_text(json.dumps(truth))
    findings = json.loads((run / "findings.json").read_text())["findings"]
    assert not any("condition_observations" in f for f in findings)

    rep = assess_run(run)
    assert {c.kind_source for c in rep.coded} <= {"text", "none"}
    assert any(c.pacp for c in rep.coded)  # coded from the text alone
    html = write_report(run).read_text(encoding="utf-8")
    assert 'id="condition"' in html and "NBI" in html
    with (run / "findings.csv").open(encoding="utf-8-sig") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(findings)
    assert "pacp_code" in rows[0] and "condition_state" in rows[0]
    assert (run / "condition.json").is_file() and (run / "condition_elements.csv").is_file()
    assert not (run / "findings.geojson").exists()  # no site: no GeoJSON, and a note says so
    assert "no portal site" in html
