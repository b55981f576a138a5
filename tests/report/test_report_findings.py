from __future__ import annotations

import copy
import csv
import json
from pathlib import Path
from typing import Any

import pytest

from culvert_vision.report.findings import (
    FindingsError,
    findings_schema,
    load_findings,
    parse_findings,
    shipped_schema_path,
    write_findings_csv,
)


def _doc(run: Path) -> dict[str, Any]:
    return json.loads((run / "findings.json").read_text())


def test_synthetic_run_validates_and_round_trips(perfect_run: Path) -> None:
    ff = load_findings(perfect_run)
    assert len(ff.findings) == 6
    again = parse_findings(ff.to_json())
    assert again.to_json() == ff.to_json()
    assert ff.to_json()["schema"] == "culvert-vision/findings/1"


def test_shipped_schema_matches_the_models() -> None:
    # `culvert-vision findings schema --out src/culvert_vision/runfolder/findings.schema.json`
    assert json.loads(shipped_schema_path().read_text()) == findings_schema()


def test_unknown_keys_are_kept(perfect_run: Path) -> None:
    doc = _doc(perfect_run)
    doc["findings"][0]["new_field"] = {"a": 1}
    doc["summary"]["rois"] = 9
    ff = parse_findings(doc)
    out = ff.to_json()
    assert out["findings"][0]["new_field"] == {"a": 1}
    assert out["summary"]["rois"] == 9


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["findings"][0].update(box=[0.5, 0.5, 0.4, 0.9]), "findings.0.box"),
        (lambda d: d["findings"][0].update(box=[0, 0, 1.5, 1]), "normalised to [0, 1]"),
        (lambda d: d["findings"][0].update(label="Maybe"), "findings.0.label"),
        (lambda d: d["findings"][0].update(clock=13.0), "clock"),
        (lambda d: d["findings"][1].update(id=d["findings"][0]["id"]), "repeated"),
        (lambda d: d.update(schema="culvert-vision/findings/9"), "not supported"),
        (lambda d: d["findings"][0]["extent"].update(angle_end_rad=-1.0), "crown"),
        (lambda d: d["findings"][0].pop("x_m"), "findings.0.x_m"),
    ],
)
def test_bad_findings_name_the_key(perfect_run: Path, mutate: Any, message: str) -> None:
    doc = copy.deepcopy(_doc(perfect_run))
    mutate(doc)
    with pytest.raises(FindingsError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_findings(doc, "x/findings.json")


def test_unplaced_finding_is_valid(perfect_run: Path) -> None:
    doc = _doc(perfect_run)
    doc["findings"][0].update(x_m=None, clock=None, clock_label=None, extent=None, center_S=None)
    f = parse_findings(doc).findings[0]
    assert not f.placed
    assert f.clock_text == "clock unknown"


def test_missing_file_says_what_it_expects(tmp_path: Path) -> None:
    with pytest.raises(FindingsError, match=r"no findings\.json"):
        load_findings(tmp_path)
    (tmp_path / "findings.json").write_text("{not json")
    with pytest.raises(FindingsError, match="not readable as JSON"):
        load_findings(tmp_path)


def test_csv_export_has_a_row_per_finding_and_defuses_formulas(
    perfect_run: Path, tmp_path: Path
) -> None:
    doc = _doc(perfect_run)
    doc["findings"][0]["rationale"] = '=HYPERLINK("http://evil","x")'
    ff = parse_findings(doc)
    p = write_findings_csv(ff.findings, tmp_path / "f.csv")
    rows = list(csv.DictReader(p.read_text(encoding="utf-8-sig").splitlines()))
    assert [r["id"] for r in rows] == [f.id for f in ff.findings]
    assert rows[0]["rationale"].startswith("'=")
    assert rows[1]["kind"] == ff.findings[1].kind
    assert float(rows[1]["x_m"]) == pytest.approx(ff.findings[1].x_m, abs=1e-3)


def test_findings_cli(perfect_run: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from culvert_vision.cli.main import build_app

    app = build_app()
    res = CliRunner().invoke(app, ["findings", "validate", str(perfect_run)])
    assert res.exit_code == 0 and "ok: 6 finding(s)" in res.output
    res = CliRunner().invoke(app, ["findings", "schema"])
    assert res.exit_code == 0 and json.loads(res.output)["$id"] == "culvert-vision/findings/1"
    out = tmp_path / "f.csv"
    res = CliRunner().invoke(app, ["findings", "csv", str(perfect_run), "--out", str(out)])
    assert res.exit_code == 0 and len(out.read_text(encoding="utf-8-sig").splitlines()) == 7
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "findings.json").write_text('{"findings": [{"id": "x"}]}')
    res = CliRunner().invoke(app, ["findings", "validate", str(bad)])
    assert res.exit_code == 2 and "findings.0.x_m" in res.output
