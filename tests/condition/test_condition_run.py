"""The issue's acceptance on a scene of known widths and sizes (``condition-check``): a
close-up survey run folder (camera-2 at the planned standoff, cracks on full-resolution crops,
regions at a third of the sensor), then ``evaluate``: crack widths within max(0.3 mm, 20 %) where
resolvable and "below resolution" where not, sizes within 20 %, condition states agreeing with
the truth for at least 80 % of the defects; and the exports a culvert owner reads."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest

from culvert_vision.app.survey import write_closeup_survey
from culvert_vision.sim.scene import load_scene
from geojson_check import check_geojson

#: Stains whose outline the offline segmentation finds within 20 % (wet staining runs in
#: streaks with dry wall between: its measured size is reported but not held to 20 %).
SIZED_KINDS = ("rust_staining", "spalling", "efflorescence")


@pytest.fixture(scope="module")
def survey(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_closeup_survey(
        load_scene("condition-check"),
        tmp_path_factory.mktemp("cond") / "survey",
        crop_px_by_kind={"cracking": 640},
        scale=0.34,
        v2=True,
    )


@pytest.fixture(scope="module")
def evaluation(survey: Path) -> dict[str, Any]:
    """``culvert-vision evaluate RUN --json``, as a user runs it."""
    from typer.testing import CliRunner

    from culvert_vision.cli.main import build_app

    res = CliRunner().invoke(build_app(), ["evaluate", str(survey), "--json"])
    assert res.exit_code == 0, res.output
    return dict(json.loads(res.output))


def _rows(ev: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {r["defect"]: r for r in ev["condition"]["defects"]}


def test_crack_widths_within_tolerance_or_below_resolution(evaluation: dict[str, Any]) -> None:
    rows = _rows(evaluation)
    hair, mid, wide = rows["C1"], rows["C2"], rows["C3"]
    # 0.2 mm at ~0.28 mm/px is under 1.5 px: a bound, never a width; the truth lies under it.
    assert hair["width_mm"] is None and hair["width_below_mm"] > 0.2 and hair["width_ok"]
    for r in (mid, wide):
        assert r["width_ok"], r
        assert abs(r["width_mm"] - r["truth_width_mm"]) <= max(0.3, 0.2 * r["truth_width_mm"])
    assert evaluation["condition"]["width_within_tolerance"] == 1.0


def test_sizes_within_20_percent(evaluation: dict[str, Any]) -> None:
    rows = [r for r in evaluation["condition"]["defects"] if r["kind"] in SIZED_KINDS]
    assert len(rows) == 4
    for r in rows:
        assert r.get("size_ok"), r
        for k in ("along_mm", "around_mm"):
            assert abs(r[k] - r[f"truth_{k}"]) <= 0.2 * r[f"truth_{k}"]


def test_condition_states_agree_with_truth(evaluation: dict[str, Any]) -> None:
    c = evaluation["condition"]
    assert c["cs_compared"] == 8
    assert c["cs_agreement"] >= 0.8
    rows = _rows(evaluation)
    assert rows["C3"]["cs"] == 3 and rows["S2"]["cs"] == 3 and rows["S1"]["cs"] == 2
    assert rows["C1"]["cs_range"] == [1, 2]  # below resolution: CS1 or CS2, flagged


def test_evaluate_json_reports_per_defect(evaluation: dict[str, Any]) -> None:
    ids = {r["defect"] for r in evaluation["condition"]["defects"]}
    assert ids == {"R1", "C1", "C2", "C3", "S1", "S2", "E1", "W1"}
    rows = _rows(evaluation)
    assert "width_error_mm" in rows["C2"] and "area_m2_error_pct" in rows["S2"]
    assert rows["C3"]["truth_cs_source"] == "scene"


def test_exports(survey: Path) -> None:
    from culvert_vision.report.render import write_report

    html = write_report(survey).read_text(encoding="utf-8")
    assert 'id="condition"' in html and "NBI" in html and "NYSDOT" in html
    assert "Suggestions for the inspector" in html and "mm</text>" not in html
    assert "CS3" in html and "FL" in html  # the wide crack: a fracture, poor
    with (survey / "findings.csv").open(encoding="utf-8-sig") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8  # one row per observation
    by_id = {r["id"]: r for r in rows}
    assert by_id["F-C3"]["pacp_code"] == "FL" and by_id["F-C3"]["condition_state"] == "CS3"
    assert by_id["F-C1"]["width_below_mm"] and by_id["F-C1"]["closer_view"] == "yes"
    assert float(by_id["F-S2"]["distance_ft"]) == pytest.approx(
        float(by_id["F-S2"]["distance_m"]) / 0.3048, abs=0.06
    )
    with (survey / "condition_elements.csv").open(encoding="utf-8-sig") as fh:
        els = {r["element"]: r for r in csv.DictReader(fh)}
    assert set(els) == {"240", "241"}
    rc = els["241"]
    total = sum(float(rc[f"cs{k}_m"]) for k in (1, 2, 3, 4))
    assert total == pytest.approx(float(rc["total_m"]), abs=0.02)
    assert float(rc["cs3_m"]) > 0
    check_geojson(
        json.loads((survey / "findings.geojson").read_text()), load_scene("condition-check")
    )


def test_an_open_ring_joint_is_measured_and_rated(tmp_path: Path) -> None:
    """culvert-110's D12: a 96 mm open joint in the concrete barrel, seen down the barrel.
    Its gap is measured from the close-up (not left to the default state) and rated CS4 by
    the config's joint thresholds (> 75 mm), as the truth has it."""
    from culvert_vision.condition.run import assess_run
    from culvert_vision.report.evaluation import evaluate_run

    run = write_closeup_survey(
        load_scene("culvert-110"), tmp_path / "j", scale=0.34, v2=True, defects=["D12"]
    )
    rep = assess_run(run)
    ev = evaluate_run(run, rep)["condition"]
    row = next(r for r in ev["defects"] if r["defect"] == "D12")
    assert row["truth_width_mm"] == pytest.approx(96.0)
    assert row["width_ok"], row
    assert abs(row["width_mm"] - 96.0) <= 0.2 * 96.0
    assert row["cs"] == row["truth_cs"] == 4
