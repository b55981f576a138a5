from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.config.rig import load_rig
from culvert_vision.geometry.wallpatch import WallPatch
from culvert_vision.report.evaluation import (
    EvaluationError,
    assessment_accuracy,
    evaluate,
    evaluate_run,
    match_matrix,
    view_quality,
    wall_distance_m,
)
from culvert_vision.report.findings import parse_findings
from synthetic_runs import (
    ErrorModel,
    aim_camera2,
    simulate_findings,
    synthetic_truth,
)

TWO_PI = 2 * math.pi

patches = st.builds(
    WallPatch.normalised,
    st.just(0.0),
    st.floats(0.05, 1.0),
    st.floats(0.0, TWO_PI - 1e-6),
    st.floats(0.0, TWO_PI - 1e-6),
).filter(lambda p: p.a_end - p.a_start > 1e-6)  # zero-area patches have no IoU


# -- matching (the patch maths itself: tests/geometry/test_wallpatch.py) ----------------------
@settings(max_examples=40, deadline=None)
@given(patches)
def test_a_patch_matches_itself_and_not_a_disjoint_one(p: WallPatch) -> None:
    far = p.shifted(dx_m=5.0)
    m, _ = match_matrix([p], [p.centre], [p, far])
    assert m.tolist() == [[True, False]]


def test_centre_inside_matches_even_with_low_iou() -> None:
    big = WallPatch(0.0, 2.0, 1.0, 3.0)
    small = WallPatch(0.9, 1.0, 1.9, 2.0)  # IoU 0.0025, centre inside the defect
    m, iou = match_matrix([small], [small.centre], [big])
    assert iou[0, 0] < 0.1 and m[0, 0]


def test_wall_distance_wraps_at_the_crown() -> None:
    d, dx, arc = wall_distance_m(1.0, 0.05, 1.0, TWO_PI - 0.05, radius_m=0.6)
    assert arc == pytest.approx(0.06) and dx == 0.0 and d == pytest.approx(0.06)


def test_assessment_accuracy_counts_unassessed_apart() -> None:
    acc = assessment_accuracy(
        ["Confirmed", "Partially Confirmed", "Not Confirmed", "Not Confirmed", None],
        [True, True, True, False, True],
    )
    assert acc["on_defects"] == pytest.approx(2 / 3)
    assert acc["on_false_alarms"] == 1.0
    assert acc["accuracy"] == pytest.approx(3 / 4)
    assert acc["unassessed"] == 1


def test_confirmed_precision_is_the_share_of_confirmed_that_are_real() -> None:
    acc = assessment_accuracy(
        ["Confirmed", "Confirmed", "Confirmed", "Partially Confirmed", "Not Confirmed", None],
        [True, False, True, False, True, False],
    )
    assert (acc["confirmed"], acc["confirmed_real"]) == (3, 2)
    assert acc["confirmed_precision"] == pytest.approx(2 / 3)
    assert assessment_accuracy(["Not Confirmed"], [True])["confirmed_precision"] is None


# -- whole runs -------------------------------------------------------------------------------
def test_perfect_oracle_run_recovers_the_truth(perfect_run: Path) -> None:
    ev = evaluate_run(perfect_run)
    assert ev["recall"] == 1.0 and ev["precision"] == 1.0
    assert ev["missed_defects"] == [] and ev["false_alarms"] == 0
    assert ev["localisation_error_m"]["max"] < 0.05
    assert ev["assessment"]["accuracy"] == 1.0
    assert ev["kind_agreement"] == 1.0
    for k, v in ev["per_kind"].items():
        assert v["recall"] == 1.0, k
    assert ev["closeup_quality"]["rois_with_pose"] == 6


def _rates(seed: int, errors: ErrorModel, n_defects: int) -> tuple[dict, dict]:
    rng = np.random.default_rng(seed)
    truth = synthetic_truth(rng, n_defects=n_defects, length_m=n_defects * 2.0)
    fl = simulate_findings(truth, errors, rng)
    for f in fl:
        f.pop("_truth")
    doc = {"schema": "culvert-vision/findings/1", "findings": fl, "summary": {}}
    return evaluate(parse_findings(doc), truth), truth


def test_injected_error_rates_are_measured_within_sampling_error() -> None:
    n = 400
    errors = ErrorModel(
        miss_rate=0.25, false_alarm_rate=0.2, jitter_m=0.01, assessment_error_rate=0.1
    )
    ev, _ = _rates(7, errors, n)
    # Binomial standard errors; 4 sigma keeps the test from flaking on a lucky seed.
    p_hit = 1 - errors.miss_rate
    assert abs(ev["recall"] - p_hit) < 4 * math.sqrt(p_hit * (1 - p_hit) / n)
    fa_per_defect = ev["false_alarms"] / n
    sd = math.sqrt(errors.false_alarm_rate * (1 - errors.false_alarm_rate) / n)
    assert abs(fa_per_defect - errors.false_alarm_rate) < 4 * sd
    expected_precision = p_hit / (p_hit + errors.false_alarm_rate)
    assert ev["precision"] == pytest.approx(expected_precision, abs=0.06)
    acc = ev["assessment"]["accuracy"]
    m = ev["assessment"]["assessed"]
    assert abs(acc - 0.9) < 4 * math.sqrt(0.09 / m)
    # Per kind: every kind's recall is near the injected rate too (about 44 defects each).
    for k, v in ev["per_kind"].items():
        if v["defects"]:
            assert abs(v["recall"] - p_hit) < 4 * math.sqrt(p_hit * (1 - p_hit) / v["defects"]), k
    assert ev["localisation_error_m"]["median"] < 0.05


def test_rates_respond_to_the_error_model() -> None:
    clean, _ = _rates(1, ErrorModel(), 60)
    bad, _ = _rates(1, ErrorModel(miss_rate=0.6, false_alarm_rate=0.8), 60)
    assert clean["recall"] == 1.0 and clean["precision"] == 1.0
    assert bad["recall"] < 0.6 and bad["precision"] < 0.6


def test_unplaced_proposals_match_nothing(perfect_run: Path) -> None:
    doc = json.loads((perfect_run / "findings.json").read_text())
    truth = json.loads((perfect_run / "truth.json").read_text())
    doc["findings"][0].update(x_m=None, clock=None, extent=None)
    ev = evaluate(parse_findings(doc), truth)
    assert ev["unplaced"] == 1
    assert ev["recall"] == pytest.approx(5 / 6)
    assert doc["findings"][0]["id"] in ev["false_alarm_ids"]


def test_view_quality_head_on_and_behind() -> None:
    rig = load_rig()
    truth = synthetic_truth(np.random.default_rng(0), n_defects=1)
    from culvert_vision.report.evaluation import truth_circle

    circle = truth_circle(truth)
    patch = WallPatch(2.0, 2.1, math.pi / 2 - 0.05, math.pi / 2 + 0.05)  # right wall, 3 o'clock
    from culvert_vision.geometry.culvert import wall_point

    c = wall_point(2.05, math.pi / 2, circle)
    pan, tilt = aim_camera2(c, 2.05)
    q = view_quality(patch, circle, rig, pan, tilt, 2.05)
    assert q["in_frame"] == 1.0
    assert q["obliquity_deg"] < 10.0
    assert q["range_m"] == pytest.approx(0.6 - 0.06, abs=0.03)
    away = view_quality(patch, circle, rig, pan + math.pi, tilt, 2.05)
    assert away["in_frame"] == 0.0


def test_evaluate_without_truth_says_why(tmp_path: Path) -> None:
    from synthetic_runs import write_synthetic_run

    run = write_synthetic_run(tmp_path / "r", n_defects=1, length_m=5.0, with_truth=False)
    with pytest.raises(EvaluationError, match="simulator run"):
        evaluate_run(run)


def test_evaluate_cli_json(perfect_run: Path) -> None:
    res = CliRunner().invoke(build_app(), ["evaluate", str(perfect_run), "--json"])
    assert res.exit_code == 0, res.output
    ev = json.loads(res.output)
    assert {"recall", "precision", "per_kind"} <= set(ev)
    assert ev["recall"] == 1.0
    text = CliRunner().invoke(build_app(), ["evaluate", str(perfect_run)])
    assert text.exit_code == 0 and "recall 100.0 %" in text.output


def test_closeup_truth_quality_reads_the_simulators_pixel_counts(perfect_run: Path) -> None:
    from culvert_vision.report.evaluation import closeup_truth_quality

    matches = [
        {"finding": "a", "defect": "D1"},
        {"finding": "b", "defect": "D2"},
        {"finding": "c", "defect": "D3"},
    ]
    seen = {"a": [({"D1": 25}, 100), ({"D1": 50}, 100)], "b": [({"D9": 10}, 100)]}
    q = closeup_truth_quality(matches, seen)
    assert q["findings_with_truth"] == 2
    assert q["defect_shown"] == 0.5  # b's close-up shows another defect, not its own
    assert q["defect_image_fraction"]["max"] == 0.5
    ev = evaluate_run(perfect_run)
    t = ev["closeup_quality"]["truth"]
    assert t["findings_with_truth"] == 6 and t["defect_shown"] == 1.0
