"""The rig study: bad configs refused naming the key, designs and jobs, the Pareto front, a
tiny study run locally, resumed without redoing finished jobs, and (slow) the same table
through Ray on a local head node."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from culvert_vision.errors import UserError
from culvert_vision.study.config import StudyConfig, load_study_config
from culvert_vision.study.run import JOBS_FILE, designs_of, jobs_of, pareto, run_study


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "study.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("body", "key"),
    [
        ("sweep: {pan_limit_deg: [60, 200]}", "sweep.pan_limit_deg"),
        ("sweep: {lens: [{name: bare, width_px: 2448}]}", "sweep.lens.0"),
        ("sweep: {lens: [{focal_mm: 8, pixel_um: 0}]}", "sweep.lens.0"),
        ("sweep: {tilt_limit_deg: []}", "sweep.tilt_limit_deg"),
        ("diameters_m: []", "diameters_m"),
        ("sweep: {pan_limit_deg: [60]}\nfoo: 1", "foo"),
    ],
)
def test_bad_configs_are_refused_naming_the_key(tmp_path, body, key) -> None:
    with pytest.raises(UserError) as e:
        load_study_config(_write(tmp_path, body))
    assert key in str(e.value), str(e.value)


def test_designs_are_the_sweeps_product_and_share_planning_jobs() -> None:
    cfg = StudyConfig.model_validate(
        {
            "diameters_m": [0.9, 1.2],
            "sweep": {"pan_limit_deg": [60, 120], "settle_s": [2, 5], "speed_m_s": [0.3, 0.5]},
        }
    )
    ds = designs_of(cfg)
    assert len(ds) == 8  # 2 x 2 x 2; the paper's rig is one of them (60 deg, 5 s, 0.3 m/s)
    assert sum(1 for _, d in ds if d.get("paper")) == 1
    jobs = jobs_of(cfg)
    # settle and speed change the field time only: 2 geometries x 2 diameters
    assert len(jobs) == 4 and all(len(j["design_ids"]) == 4 for j in jobs)
    assert len({j["key"] for j in jobs}) == 4


def test_pareto_front() -> None:
    per = [
        {"design": "a", "r": 0.9, "t": 100.0},
        {"design": "b", "r": 0.8, "t": 80.0},
        {"design": "c", "r": 0.7, "t": 90.0},  # beaten by b on both
        {"design": "d", "r": 0.9, "t": 120.0},  # beaten by a
    ]
    assert pareto(per, ("r", True), ("t", False)) == ["a", "b"]


TINY = """
name: tiny
diameters_m: [1.2]
scene_length_m: 6
defects_per_scene: 2
waypoint_spacing_m: 5
sweep:
  pan_limit_deg: [60]
  tilt_limit_deg: [22.5, 45]
"""


@pytest.fixture(scope="module")
def resumed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str], dict[str, Any]]:
    """The tiny study run locally one job, then resumed to the end: its folder, the jobs
    file's lines after the first part, and the final result (the Ray test's reference)."""
    tmp = tmp_path_factory.mktemp("study")
    cfg = load_study_config(_write(tmp, TINY))
    out = tmp / "out"
    part = run_study(cfg, out, workers=1, max_jobs=1)
    assert part["jobs"] == {"total": 2, "done": 1}
    lines = (out / JOBS_FILE).read_text().splitlines()
    return out, lines, run_study(cfg, out, workers=1)


@pytest.mark.slow
def test_a_study_runs_and_resumes_without_redoing_jobs(
    tmp_path: Path, resumed: tuple[Path, list[str], dict[str, Any]]
) -> None:
    out, lines, full = resumed
    assert len(lines) == 2  # the config line and one job
    assert full["jobs"] == {"total": 2, "done": 2}
    lines = (out / JOBS_FILE).read_text().splitlines()
    assert len(lines) == 3  # the finished job was not run again
    for name in ("study.csv", "study.json", "study.html"):
        assert (out / name).stat().st_size > 0
    doc = json.loads((out / "study.json").read_text())
    by = {r["design"]: r for r in doc["per_design"]}
    # More tilt reaches the crown and the invert's shoulders: never less of the wall.
    assert by["D002"]["reachable_share"] >= by["D001"]["reachable_share"]
    assert doc["best"]["design"] in by
    assert "paper" in doc["paper"]["text"]
    # Another config in the same folder is refused, not mixed in.
    other = load_study_config(_write(tmp_path, TINY.replace("tiny", "other")))
    with pytest.raises(UserError, match="another config"):
        run_study(other, out, workers=1)


@pytest.mark.slow
def test_ray_gives_the_same_table(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, resumed: tuple[Path, list[str], dict[str, Any]]
) -> None:
    """The same rows as the local study (resumed half-way: the same as one run whole)."""
    pytest.importorskip("ray")
    # Ray 2.5x+ clusters want a token (as a real one would): one of the test's own, read by
    # the head node and by the study's client from RAY_AUTH_TOKEN_PATH
    token = tmp_path / "ray-token"
    token.write_text(__import__("secrets").token_hex(32))
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))
    ray_bin = shutil.which("ray") or str(Path(__import__("sys").executable).with_name("ray"))
    cfg = load_study_config(_write(tmp_path, TINY))
    port = "6391"
    subprocess.run(
        [ray_bin, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
         "--num-cpus=1", "--include-dashboard=false", "--disable-usage-stats"],
        check=True, capture_output=True, timeout=180,
    )  # fmt: skip
    try:
        remote = run_study(cfg, tmp_path / "ray", ray_address=f"127.0.0.1:{port}")
    finally:
        subprocess.run([ray_bin, "stop"], capture_output=True, timeout=120)
    assert remote["rows"] == resumed[2]["rows"]
