"""`culvert-vision plan ROIS.json`: the issue's input and output JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from planning_helpers import patch
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.geometry import CulvertCircle
from culvert_vision.planning import RoiTarget, plan_viewpoints

runner = CliRunner()


def _request(tmp_path: Path, circle: CulvertCircle) -> tuple[Path, list[RoiTarget]]:
    rois = [
        patch(circle, 2.0, np.pi / 2, 0.1, 0.1, roi_id="W01-R1"),
        patch(circle, 2.5, 0.3, 0.2, 0.1, roi_id="W01-R2"),
        patch(circle, -0.5, np.pi, 0.2, 0.2, roi_id="W01-R3"),
    ]
    req = {
        "culvert": {
            "radius_m": circle.radius_m,
            "center_y_m": circle.center_y_m,
            "center_z_m": circle.center_z_m,
        },
        "robot_x_m": 0.0,
        "rois": [{"id": r.id, "points_S": r.points_S.tolist()} for r in rois],
    }
    p = tmp_path / "rois.json"
    p.write_text(json.dumps(req))
    return p, rois


def test_plan_json_round_trip(tmp_path: Path, rig, cfg, circle) -> None:
    p, rois = _request(tmp_path, circle)
    res = runner.invoke(build_app(), ["plan", str(p), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert set(out) == {"rois", "settings", "schedule"}
    assert [r["id"] for r in out["rois"]] == ["W01-R1", "W01-R2", "W01-R3"]
    for r in out["rois"]:
        assert set(r) == {"id", "feasible", "reason", "pan_deg", "tilt_deg", "x_m", "cost", "terms"}
        assert {"coverage", "centering", "size", "obliquity", "range", "range_m"} <= set(r["terms"])
    assert out["rois"][0]["feasible"] and out["rois"][0]["reason"] is None
    assert not out["rois"][2]["feasible"] and out["rois"][2]["reason"]
    for key in ("standoff_m", "target_area_fraction", "margin_fraction", "grid_sizes"):
        assert key in out["settings"]
    for s in out["schedule"]:
        assert set(s) == {"x_m", "pan_deg", "tilt_deg", "roi_ids"}
    # The same as the Python API (degrees at the edge only).
    plan = plan_viewpoints(rois, circle, 0.0, rig, cfg)
    assert json.loads(json.dumps(plan.to_json())) == out
    assert np.isclose(out["rois"][0]["pan_deg"], np.rad2deg(plan.rois[0].pan_rad))
    assert out["rois"][2]["pan_deg"] is None or np.isfinite(out["rois"][2]["pan_deg"])


def test_plan_human_output_and_config_option(tmp_path: Path, circle) -> None:
    p, _ = _request(tmp_path, circle)
    conf = tmp_path / "planner.yaml"
    conf.write_text("standoff_m: 0.7\nmerge: false\n")
    res = runner.invoke(build_app(), ["plan", str(p), "--config", str(conf)])
    assert res.exit_code == 0, res.output
    assert "W01-R1" in res.output and "infeasible" in res.output and "schedule" in res.output
    res = runner.invoke(build_app(), ["plan", str(p), "--config", str(conf), "--json"])
    assert json.loads(res.output)["settings"]["standoff_m"] == 0.7


def test_plan_bad_input_is_a_clear_error(tmp_path: Path) -> None:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"culvert": {"radius_m": 0.6}, "rois": []}))
    res = runner.invoke(build_app(), ["plan", str(p)])
    assert res.exit_code == 2 and "center_y_m" in " ".join(res.output.split())
    p.write_text(
        json.dumps(
            {
                "culvert": {"radius_m": 0.6, "center_y_m": 0, "center_z_m": 0},
                "rois": [{"id": "a", "points_S": [[1, 2]]}],
            }
        )
    )
    res = runner.invoke(build_app(), ["plan", str(p)])
    text = " ".join(res.output.split())
    assert res.exit_code == 2 and "rois[0]" in text and "(N, 3)" in text
    res = runner.invoke(build_app(), ["plan", str(tmp_path / "missing.json")])
    assert res.exit_code == 2 and "no such file" in " ".join(res.output.split())
