"""Runs written before the condition coding (no v2 fields, no culvert sections in truth.json, no
site) still load, report and export: kinds come from the keyword map, the report carries a
condition section, findings.csv keeps one row per finding with the PACP columns added."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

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


@pytest.mark.slow
def test_culvert_110_report_carries_codes_states_and_the_suggested_rating(tmp_path: Path) -> None:
    # The demo's culvert, its first 20 m (the metal extension, the junction, the concrete
    # barrel's first cracks), flown with the perfect oracle at a quarter of the resolution.
    from typer.testing import CliRunner

    from culvert_vision.cli.main import build_app
    from culvert_vision.sim.scene import load_scene

    args = ["inspect", "--sim", "culvert-110", "--vlm", "sim-oracle", "--out", str(tmp_path)]
    res = CliRunner().invoke(
        build_app(), [*args, "--quiet", "--length", "20", "--camera-scale", "0.25", "--no-report"]
    )
    assert res.exit_code == 0, res.output[-600:]
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    html = write_report(run).read_text(encoding="utf-8")
    cond = json.loads((run / "condition.json").read_text())
    codes = {f["pacp"] for f in cond["findings"] if f["pacp"]}
    assert {"SCP", "JOM"} <= codes  # rust/corrosion on the steel, the offset junction
    assert any(f["cs"] for f in cond["findings"])
    nbi = cond["summary"]["nbi"]
    assert nbi["suggestion"] is True and 0 <= nbi["rating"] <= 9 and nbi["rule"]
    assert f"NBI {nbi['rating']}" in html and "SCP" in html and "CS" in html
    with (run / "findings.csv").open(encoding="utf-8-sig") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(cond["findings"])  # one row per observation
    from geojson_check import check_geojson

    check_geojson(json.loads((run / "findings.geojson").read_text()), load_scene("culvert-110"))


def test_report_cli_takes_a_culvert_description_and_names_a_bad_one(
    noisy_run: Path, tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from culvert_vision.cli.main import build_app

    run = tmp_path / "run"
    shutil.copytree(noisy_run, run)
    good = tmp_path / "culvert.yaml"
    good.write_text(
        "culvert: {length_m: 40, diameter_m: 1.2}\n"
        "sections: [{x_m: [0, 40], material: concrete}]\n"
        "site: {portal_lat_deg: 43.2, portal_lon_deg: -78.6, azimuth_deg: 90}\n"
    )
    res = CliRunner().invoke(build_app(), ["report", str(run), "--culvert", str(good)])
    assert res.exit_code == 0, res.output
    gj = json.loads((run / "findings.geojson").read_text())
    barrel = gj["features"][0]["geometry"]["coordinates"]
    assert barrel[1][0] > barrel[0][0] and barrel[1][1] == pytest.approx(barrel[0][1])  # east
    with (run / "condition_elements.csv").open(encoding="utf-8-sig") as fh:
        assert [r["element"] for r in csv.DictReader(fh)] == ["241"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("culvert: {length_m: 40, diameter_m: 1.2}\nsections: []\n")
    res = CliRunner().invoke(build_app(), ["report", str(run), "--culvert", str(bad)])
    assert res.exit_code == 2 and "sections" in res.output
