"""Repeat inspections: tracking defects across runs (report/history*.py, `culvert-vision history`).

Scenario runs are copies of one synthetic run with edited findings: odometry shifted by 0.4 m
with centimetre jitter, one defect grown, one gone where the later run imaged it, one beyond
the later run's reach, one new, one label changed."""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.report.evaluation import WallPatch
from culvert_vision.report.findings import Finding
from culvert_vision.report.history import (
    HistoryConfig,
    HistoryError,
    RunRecord,
    estimate_offset,
    track_history,
)
from culvert_vision.report.history_html import render_history
from culvert_vision.report.history_io import history_of_runs
from synthetic_runs import HOSTILE_RATIONALE, grow, shift_finding, write_synthetic_run

OFFSET_M = 0.4
# Indices (in x order) of the synthetic run's six findings (seed 3: x = 1.4, 7.4, 12.0, 19.3,
# 21.7, 29.1 m).
GROWN, LABEL_CHANGED, RESOLVED, NOT_REVISITED = 1, 2, 3, (4, 5)


def _copy_run(
    src: Path, dst: Path, edit: Callable[[dict[str, Any], list[dict[str, Any]]], None], days: int
) -> Path:
    """A copy of a run folder whose findings and journal ``edit`` changes in place, started
    ``days`` later."""
    shutil.copytree(src, dst)
    doc = json.loads((dst / "findings.json").read_text())
    events = [json.loads(line) for line in (dst / "journal.jsonl").read_text().splitlines()]
    edit(doc, events)
    doc["mission_id"] = dst.name
    (dst / "findings.json").write_text(json.dumps(doc))
    (dst / "journal.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
    m = json.loads((dst / "mission.json").read_text())
    m["mission_id"] = dst.name
    m["started"] = (datetime.fromisoformat(m["started"]) + timedelta(days=days)).isoformat()
    (dst / "mission.json").write_text(json.dumps(m))
    return dst


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("history")
    a0 = write_synthetic_run(root / "src", seed=3, n_defects=6)
    originals = json.loads((a0 / "findings.json").read_text())["findings"]
    ids = [f["id"] for f in sorted(originals, key=lambda f: f["x_m"])]

    def edit_a(doc: dict[str, Any], events: list[dict[str, Any]]) -> None:
        by_id = {f["id"]: f for f in doc["findings"]}
        by_id[ids[LABEL_CHANGED]]["label"] = "Not Confirmed"

    def edit_b(doc: dict[str, Any], events: list[dict[str, Any]]) -> None:
        rng = np.random.default_rng(7)
        keep = []
        for f in sorted(doc["findings"], key=lambda f: f["x_m"]):
            i = ids.index(f["id"])
            if i == RESOLVED or i in NOT_REVISITED:
                continue
            shift_finding(f, OFFSET_M + float(rng.normal(0.0, 0.01)))
            if i == GROWN:
                grow(f, 1.6, 1.4)
            if i == LABEL_CHANGED:
                f["label"] = "Confirmed"
                f["description"] = HOSTILE_RATIONALE
            keep.append(f)
        new = json.loads(json.dumps(keep[0]))
        new["id"] = "W03-R9"
        new["closeups"] = []
        shift_finding(new, 16.5 + OFFSET_M - new["x_m"])
        new["clock"], new["clock_label"] = 3.0, "3 o'clock"
        new["extent"]["angle_start_rad"] = math.pi / 2 - 0.2
        new["extent"]["angle_end_rad"] = math.pi / 2 + 0.2
        keep.append(new)
        doc["findings"] = keep
        # The later run stopped after waypoint 3 (x = 15.4 m): 21.7 m and on were not imaged.
        events[:] = [
            e
            for e in events
            if not (e["type"] == "observation" and e["event"]["frame"]["x_m"] > 16)
        ]
        for e in events:
            if e["type"] == "observation":
                e["event"]["frame"]["x_m"] += OFFSET_M

    a = _copy_run(a0, root / "run-a", edit_a, days=0)
    b = _copy_run(a0, root / "run-b", edit_b, days=30)
    return {"a": a, "b": b, "ids": ids}


@pytest.fixture(scope="module")
def history(scenario: dict[str, Any]) -> dict[str, Any]:
    # Given out of order on purpose: the runs are sorted by their start times.
    return history_of_runs([scenario["b"], scenario["a"]]).to_json()


def _track_of(h: dict[str, Any], finding_id: str) -> dict[str, Any]:
    return next(t for t in h["tracks"] if t["entries"][0]["finding_id"] == finding_id)


def test_runs_ordered_by_start_and_offset_recovered(history: dict[str, Any]) -> None:
    assert history["order"] == "by mission start time"
    assert [r["mission_id"] for r in history["runs"]] == ["run-a", "run-b"]
    off = history["runs"][1]["offset"]
    assert abs(off["offset_m"] - OFFSET_M) < 0.05
    assert off["pairs"] >= 2
    assert history["offsets_m"][0] == 0.0


def test_statuses(history: dict[str, Any], scenario: dict[str, Any]) -> None:
    ids = scenario["ids"]
    status = {i: _track_of(history, ids[i])["entries"][1]["status"] for i in range(6)}
    assert status[GROWN] == "grown"
    assert _track_of(history, ids[GROWN])["entries"][1]["area_ratio"] == pytest.approx(
        1.6 * 1.4, rel=1e-6
    )
    assert status[RESOLVED] == "resolved"
    res = _track_of(history, ids[RESOLVED])["entries"][1]
    assert res["coverage"] >= 0.5 and res["covered_by"] == "frames/W03.png"
    for i in NOT_REVISITED:
        assert status[i] == "not_revisited"
    # Shifted by 0.4 m, these match only because the offset was removed.
    assert status[0] == "persisting" and status[LABEL_CHANGED] == "persisting"
    new = [t for t in history["tracks"] if t["first_run"] == 1]
    assert [t["status"] for t in new] == ["new"]
    assert new[0]["entries"][0]["finding_id"] == "W03-R9"
    assert abs(new[0]["x_ref_m"] - 16.5) < 0.05
    assert history["counts"]["latest"] == {
        "baseline": 0,
        "new": 1,
        "persisting": 2,
        "grown": 1,
        "shrunk": 0,
        "reappeared": 0,
        "resolved": 1,
        "not_revisited": 2,
    }
    assert history["flagged"]["new"] == [new[0]["id"]]


def test_frame_without_an_answer_does_not_resolve(scenario: dict[str, Any], tmp_path: Path) -> None:
    """A frame whose proposal failed looked at nothing: the defect it covered is 'not
    revisited', not 'resolved'."""

    def fail_w03(doc: dict[str, Any], events: list[dict[str, Any]]) -> None:
        for e in events:
            if e["type"] == "proposal" and e["event"]["proposal"]["waypoint"] == 3:
                e["event"]["proposal"].update(rois=[], failure_kind="timeout")

    c = _copy_run(scenario["b"], tmp_path / "run-c", fail_w03, days=1)
    h = history_of_runs([scenario["a"], c]).to_json()
    e = _track_of(h, scenario["ids"][RESOLVED])["entries"][1]
    assert e["status"] == "not_revisited" and e["coverage"] < 0.5


def test_label_change_reported(history: dict[str, Any], scenario: dict[str, Any]) -> None:
    t = _track_of(history, scenario["ids"][LABEL_CHANGED])
    assert t["label_changes"] == [{"run": 1, "from": "Not Confirmed", "to": "Confirmed"}]
    assert t["entries"][1]["label_change"] == {"from": "Not Confirmed", "to": "Confirmed"}
    assert history["flagged"]["label_changed"] == [t["id"]]


def test_without_offset_removal_matching_breaks(scenario: dict[str, Any]) -> None:
    """The 0.4 m offset matters: taken as recorded, the small defects no longer match, and
    the history says the runs look misaligned."""
    h = history_of_runs([scenario["a"], scenario["b"]], HistoryConfig(estimate_offsets=False))
    assert h.offsets[1].offset_m == 0.0
    d = h.to_json()
    assert d["counts"]["latest"]["new"] > 1
    assert any("misaligned" in n for n in d["notes"])
    assert not any("misaligned" in n for n in history_of_runs([scenario["a"], scenario["b"]]).notes)


def _patch_finding(fid: str, x0: float, x1: float, a0: float, a1: float, **kw: Any) -> Finding:
    return Finding.model_validate(
        {
            "id": fid,
            "x_m": 0.5 * (x0 + x1),
            "clock": None,
            "box": [0.1, 0.1, 0.2, 0.2],
            "extent": {"x_min_m": x0, "x_max_m": x1, "angle_start_rad": a0, "angle_end_rad": a1},
            **kw,
        }
    )


def test_offset_estimate_robust_to_outliers_and_new_defects() -> None:
    rng = np.random.default_rng(5)
    ref = []
    for k in range(10):
        x = 3.0 * k + float(rng.uniform(0, 1))
        a = float(rng.uniform(0, 2 * math.pi))
        ref.append(WallPatch.normalised(x, x + float(rng.uniform(0.1, 0.5)), a, a + 0.4))
    run = [
        WallPatch.normalised(
            p.x_min + 0.4 + float(rng.normal(0, 0.01)),
            p.x_max + 0.4 + float(rng.normal(0, 0.01)),
            p.a_start,
            p.a_end,
        )
        for p in ref[:8]
    ]
    run += [WallPatch.normalised(1.5, 1.8, 0.0, 0.5), WallPatch.normalised(9.9, 10.3, 3.0, 3.4)]
    est = estimate_offset(ref, run)
    assert abs(est.offset_m - 0.4) < 0.05
    assert est.pairs >= 8


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(3, 12),
    offset=st.floats(-1.5, 1.5),
    seed=st.integers(0, 2**16),
)
def test_offset_recovered_property(n: int, offset: float, seed: int) -> None:
    """Any constant offset within the search window comes back within 5 cm, with 1 cm jitter,
    a missed defect and a new one, patches anywhere around the wall (across the crown too)."""
    rng = np.random.default_rng(seed)
    ref = []
    for k in range(n):
        x = 2.5 * k + float(rng.uniform(0, 0.5))
        a = float(rng.uniform(0, 2 * math.pi))
        ref.append(
            WallPatch.normalised(x, x + float(rng.uniform(0.1, 0.5)), a, a + rng.uniform(0.2, 1))
        )
    run = [
        WallPatch.normalised(
            p.x_min + offset + float(rng.normal(0, 0.01)),
            p.x_max + offset + float(rng.normal(0, 0.01)),
            p.a_start,
            p.a_end,
        )
        for p in ref[1:]
    ]
    run.append(WallPatch.normalised(2.5 * n + 1.0, 2.5 * n + 1.3, 1.0, 1.5))
    est = estimate_offset(ref, run)
    assert abs(est.offset_m - offset) < 0.05


def test_odometry_scale_error_is_noted() -> None:
    """A 1 % odometry scale error (0.6 m over 60 m) is measured and said; 1 cm noise alone
    gives no note."""
    c = CulvertCircle(0.6, 0.0, 0.0)
    xs = np.linspace(2.0, 62.0, 13)
    ref = [_patch_finding(f"A{k}", x, x + 0.5, 1.0, 1.6) for k, x in enumerate(xs)]

    def later(scale: float) -> RunRecord:
        rng = np.random.default_rng(2)
        fl = []
        for k, x in enumerate(xs):
            x1 = 0.3 + scale * x + float(rng.normal(0, 0.01))
            fl.append(_patch_finding(f"B{k}", x1, x1 + 0.5, 1.0, 1.6))
        return RunRecord("r2", fl, c)

    h = track_history([RunRecord("r1", ref, c), later(1.01)], reorder=False)
    assert h.offsets[1].trend_m_per_m == pytest.approx(0.01, abs=0.002)
    assert any("scale error" in n for n in h.notes)
    h0 = track_history([RunRecord("r1", ref, c), later(1.0)], reorder=False)
    assert abs(h0.offsets[1].offset_m - 0.3) < 0.01
    assert not any("scale error" in n for n in h0.notes)


def test_offset_not_estimated_from_one_pair() -> None:
    ref = [WallPatch.normalised(2.0, 2.3, 1.0, 1.4)]
    est = estimate_offset(ref, [WallPatch.normalised(2.4, 2.7, 1.0, 1.4)])
    assert est.offset_m == 0.0 and est.method.startswith("none")


def test_track_across_the_crown_and_reappearing() -> None:
    """A patch across the crown matches its wrapped description; a track missed in run 2
    without images is not revisited, and reappears in run 3; shrinking is reported."""
    c = CulvertCircle(0.6, 0.0, 0.0)
    other = [
        _patch_finding("B", 5.0, 5.3, 2.0, 2.4),
        _patch_finding("C", 9.0, 9.3, 3.0, 3.4),
    ]
    r1 = RunRecord("r1", [_patch_finding("A", 1.0, 1.4, 6.0, 6.6), *other], c)
    r2 = RunRecord("r2", list(other), c)
    r3 = RunRecord("r3", [_patch_finding("A3", 1.0, 1.4, 0.0, 0.2), *other], c)
    h = track_history([r1, r2, r3], reorder=False).to_json()
    a = h["tracks"][0]
    assert [e["status"] for e in a["entries"]] == ["baseline", "not_revisited", "shrunk"]
    assert a["entries"][2]["finding_id"] == "A3"
    assert h["counts"]["tracks"] == 3
    r3b = RunRecord("r3", [_patch_finding("A3", 1.0, 1.4, 6.1, 6.55), *other], c)
    h2 = track_history([r1, r2, r3b], reorder=False).to_json()
    assert [e["status"] for e in h2["tracks"][0]["entries"]][-1] == "reappeared"


def test_crack_that_lengthens_is_grown_and_unplaced_findings_are_listed() -> None:
    """A crack 2.5 times longer but a little narrower (area x 1.75, under the factor 2) has
    grown; a finding without a place on the wall is listed, not tracked."""
    c = CulvertCircle(0.6, 0.0, 0.0)
    r1 = RunRecord("r1", [_patch_finding("K", 3.0, 3.2, 1.0, 1.5)], c)
    lost = Finding.model_validate({"id": "U1", "x_m": None, "clock": None, "box": [0, 0, 1, 1]})
    r2 = RunRecord("r2", [_patch_finding("K2", 2.9, 3.4, 1.05, 1.4), lost], c)
    h = track_history([r1, r2], reorder=False).to_json()
    (t,) = h["tracks"]
    e = t["entries"][1]
    assert e["status"] == "grown"
    assert e["area_ratio"] == pytest.approx(1.75) and e["extent_ratio"][0] == pytest.approx(2.5)
    assert h["runs"][1]["unplaced_findings"] == ["U1"]
    assert t["area_growth_since_first"] == pytest.approx(1.75)


def test_needs_two_runs_and_one_culvert(tmp_path: Path) -> None:
    with pytest.raises(HistoryError, match="two or more"):
        track_history([RunRecord("r1", [], CulvertCircle(0.6, 0.0, 0.0))])
    a = write_synthetic_run(tmp_path / "a", seed=1, n_defects=2, length_m=10.0)
    b = write_synthetic_run(tmp_path / "b", seed=2, n_defects=2, length_m=10.0)
    doc = json.loads((b / "findings.json").read_text())
    doc["scene"] = "culvert-110"
    (b / "findings.json").write_text(json.dumps(doc))
    with pytest.raises(HistoryError, match="different culverts"):
        history_of_runs([a, b])
    assert history_of_runs([a, b], any_culvert=True).runs[1].scene == "culvert-110"


def test_html_escapes_vlm_text(scenario: dict[str, Any]) -> None:
    html = render_history(history_of_runs([scenario["a"], scenario["b"]]))
    assert "<script>" not in html and 'onerror="' not in html
    assert "&lt;script&gt;" in html
    assert 'class="wallmap"' in html and "st-grown" in html and "st-resolved" in html
    assert "http://" not in html.replace('xmlns="http://www.w3.org/2000/svg"', "")
    # Each sighting with a close-up shows it, embedded: 6 in run 1, 3 in run 2 (the new one
    # has none).
    assert html.count('<img class="thumb" src="data:image/jpeg;base64,') == 9
    plain = render_history(history_of_runs([scenario["a"], scenario["b"]]), images=False)
    assert 'class="thumb"' not in plain and len(plain) < len(html) / 3


def test_html_refuses_closeup_paths_leaving_the_run(
    scenario: dict[str, Any], tmp_path: Path
) -> None:
    def escape_path(doc: dict[str, Any], events: list[dict[str, Any]]) -> None:
        doc["findings"][0]["closeups"][0]["path"] = (
            "../run-a/" + doc["findings"][0]["closeups"][0]["path"]
        )

    c = _copy_run(scenario["b"], tmp_path / "run-c", escape_path, days=1)
    html = render_history(history_of_runs([scenario["a"], c]))
    assert "leaves the run" in html
    assert html.count('<img class="thumb"') == 8


def test_cli_json_and_html(scenario: dict[str, Any], tmp_path: Path) -> None:
    out = tmp_path / "history.html"
    r = CliRunner().invoke(
        build_app(),
        ["history", str(scenario["b"]), str(scenario["a"]), "--json", "--out", str(out)],
    )
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["schema"] == "culvert-vision/history/1"
    for key in ("runs", "tracks", "offsets_m", "counts", "flagged", "settings", "order"):
        assert key in d
    assert abs(d["offsets_m"][1] - OFFSET_M) < 0.05
    assert {"id", "status", "entries", "label_changes", "x_ref_m"} <= set(d["tracks"][0])
    assert "&lt;script&gt;" in out.read_text()
    text = CliRunner().invoke(build_app(), ["history", str(scenario["a"]), str(scenario["b"])])
    assert text.exit_code == 0 and "grown" in text.stdout and "resolved" in text.stdout
    bad = CliRunner().invoke(build_app(), ["history", str(scenario["a"])])
    assert bad.exit_code == 2 and "two or more" in bad.output


@pytest.mark.slow
def test_two_simulated_missions_track_every_defect(tmp_path: Path) -> None:
    """Two smoke missions (seeds 1 and 2): every finding of the first persists in the second."""
    app = build_app()
    runs = []
    for seed in (1, 2):
        out = tmp_path / f"s{seed}"
        r = CliRunner().invoke(
            app,
            [
                "inspect", "--sim", "smoke", "--vlm", "sim-oracle", "--camera-scale", "0.25",
                "--quiet", "--no-report", "--seed", str(seed), "--out", str(out),
            ],
        )  # fmt: skip
        assert r.exit_code == 0, r.output
        runs += sorted(p for p in out.iterdir() if p.is_dir())
    r = CliRunner().invoke(app, ["history", *map(str, runs), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    first = json.loads((runs[0] / "findings.json").read_text())["findings"]
    baseline = [t for t in d["tracks"] if t["first_run"] == 0]
    assert len(baseline) == len(first) > 0
    assert all(t["entries"][1]["status"] == "persisting" for t in baseline)
    assert d["counts"]["latest"]["new"] == 0
    assert abs(d["offsets_m"][1]) < 0.1


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n_views=st.integers(0, 12),
    closeups=st.integers(0, 4),
)
def test_best_coverage_batched_matches_view_by_view(seed: int, n_views: int, closeups: int) -> None:
    """The batched coverage (views of one camera in one array) gives exactly the fractions of
    view_coverage one view at a time, and the same best view (the first of the best), for
    frames and close-ups of two cameras at their own ranges, patches across the crown too."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.report.history import View, best_coverage, view_coverage

    rng = np.random.default_rng(seed)
    rig = load_rig()
    circle = CulvertCircle(0.6, 0.0, 0.05)
    x0 = float(rng.uniform(0.0, 30.0))
    a0 = float(rng.uniform(0.0, 2 * math.pi))
    patch = WallPatch(x0, x0 + float(rng.uniform(0.05, 1.0)), a0, a0 + float(rng.uniform(0.1, 2)))
    views = [
        View("frame", f"f{i}", rig.T_S_C1(x0 + float(rng.uniform(-6.0, 3.0))), rig.camera1)
        for i in range(n_views)
    ]
    for i in range(closeups):
        pan, tilt = float(rng.uniform(-3.0, 3.0)), float(rng.uniform(-1.2, 1.2))
        T = rig.T_S_C2(pan, tilt, x0 + float(rng.uniform(-1.0, 1.0)))
        views.insert(int(rng.integers(0, len(views) + 1)), View("closeup", f"c{i}", T, rig.camera2))
    if views and rng.random() < 0.3:
        views.append(views[0])  # a tie: the first keeps it
    cfg = HistoryConfig()
    one_by_one = [
        view_coverage(
            patch,
            circle,
            v,
            cfg.closeup_max_range_m if v.kind == "closeup" else cfg.frame_max_range_m,
        )
        for v in views
    ]
    best, where = 0.0, None
    for v, c in zip(views, one_by_one, strict=True):
        if c > best:
            best, where = c, v.path
    assert best_coverage(patch, circle, views, cfg) == (best, where)
    frames = [i for i, v in enumerate(views) if v.kind == "frame"]
    if frames:
        from culvert_vision.report.evaluation import patch_in_views

        Ts = np.stack([views[i].T_S_C for i in frames])
        batched = patch_in_views(patch, circle, rig.camera1, Ts, cfg.frame_max_range_m)
        assert batched.tolist() == [one_by_one[i] for i in frames]
