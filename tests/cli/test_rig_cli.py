"""`culvert-vision rig show` and `culvert-vision fit-culvert`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.geometry import CulvertCircle, wall_point

runner = CliRunner()


def test_rig_show_json_has_the_issue_fields() -> None:
    res = runner.invoke(build_app(), ["rig", "show", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    for cam in ("camera1", "camera2"):
        assert set(d[cam]) == {"width", "height", "fx", "fy", "cx", "cy"}
    for name in ("T_S_C1", "T_S_G0", "T_G_C2"):
        assert np.asarray(d[name]).shape == (4, 4)
    assert d["pan_limits_deg"] == [-60.0, 60.0] and d["tilt_limits_deg"] == [-22.5, 22.5]
    np.testing.assert_allclose(np.asarray(d["T_S_C1"])[:3, 2], [1, 0, 0])


def test_fit_culvert_from_npy_and_csv(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pts = wall_point(
        rng.uniform(0, 5, 600), rng.uniform(0, 2 * np.pi, 600), CulvertCircle(0.6, 0.0, -0.2)
    )
    np.save(tmp_path / "p.npy", pts)
    np.savetxt(tmp_path / "p.csv", pts, delimiter=",", header="x,y,z", comments="")
    for f in ("p.npy", "p.csv"):
        res = runner.invoke(build_app(), ["fit-culvert", str(tmp_path / f), "--json"])
        assert res.exit_code == 0, res.output
        d = json.loads(res.output)
        assert abs(d["radius_m"] - 0.6) < 1e-3 and d["inliers"] == 600


def test_fit_culvert_reports_bad_input_without_traceback(tmp_path: Path) -> None:
    np.save(tmp_path / "two.npy", np.zeros((10, 2)))
    res = runner.invoke(build_app(), ["fit-culvert", str(tmp_path / "two.npy")])
    assert res.exit_code == 2 and "N x 3" in res.output and "Traceback" not in res.output
    np.save(
        tmp_path / "flat.npy", np.column_stack([np.arange(50.0), np.arange(50.0), np.zeros(50)])
    )
    res = runner.invoke(build_app(), ["fit-culvert", str(tmp_path / "flat.npy")])
    assert res.exit_code == 2 and "error" in res.output
