"""coverage.json: written and read back, a malformed one refused naming the problem, and the
report's table and wall-map shades drawn from it."""

from __future__ import annotations

import json

import pytest

from culvert_vision.report.coverage import coverage_panel, coverage_shades
from culvert_vision.report.wallmap import wall_map_svg
from culvert_vision.runfolder.coverage import read_coverage, write_coverage
from culvert_vision.runfolder.errors import RunFolderError
from culvert_vision.runfolder.layout import COVERAGE_JSON, COVERAGE_SCHEMA


def _doc(nx: int = 4, na: int = 8) -> dict:
    best2 = [[None] * na for _ in range(nx)]
    best2[1][2] = 0.3
    best2[2][2] = 0.4  # a run of two cells along x at one angle: one shade
    best1 = [[4.0] * na for _ in range(nx)]
    return {
        "schema": COVERAGE_SCHEMA,
        "grid": {"x0_m": 0.0, "cell_x_m": 0.5, "nx": nx, "n_around": na},
        "under_water": [False] * na,
        "thresholds_mm": [0.5, 5.0],
        "cameras": {
            "camera1": {
                "images": 2,
                "best_mm": best1,
                "shares": {"0.5": 0.0, "5": 1.0, "any": 1.0},
            },
            "camera2": {
                "images": 1,
                "best_mm": best2,
                "shares": {"0.5": 2 / 32, "5": 2 / 32, "any": 2 / 32},
            },
        },
    }


def test_round_trip_and_report(tmp_path) -> None:
    write_coverage(tmp_path, _doc())
    doc = read_coverage(tmp_path)
    assert doc is not None and doc["grid"]["nx"] == 4
    panel = coverage_panel(doc)
    assert panel.thresholds == ["0.5", "5"]
    assert panel.rows[1][0] == "camera-2" and panel.rows[1][2][0] == "6.2 %"
    shades = coverage_shades(doc)
    cam2 = [s for s in shades if "camera-2 at ≤ 0.5" in s.title]
    assert (
        len(cam2) == 1
        and cam2[0].x_min == pytest.approx(0.5)
        and cam2[0].x_max == pytest.approx(1.5)
    )
    svg = wall_map_svg([], 2.0, shades=shades)
    assert svg.count('class="cov"') == len(shades)


def test_no_file_and_bad_files(tmp_path) -> None:
    assert read_coverage(tmp_path) is None
    bad = _doc()
    bad["cameras"]["camera2"]["best_mm"] = bad["cameras"]["camera2"]["best_mm"][:3]
    (tmp_path / COVERAGE_JSON).write_text(json.dumps(bad))
    with pytest.raises(RunFolderError, match=r"camera2\.best_mm"):
        read_coverage(tmp_path)
    (tmp_path / COVERAGE_JSON).write_text("{")
    with pytest.raises(RunFolderError, match="not readable"):
        read_coverage(tmp_path)
    with pytest.raises(ValueError, match="schema"):
        write_coverage(tmp_path, {"schema": "x"})
