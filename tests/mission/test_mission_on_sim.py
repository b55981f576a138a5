"""Missions in the simulated culvert (``smoke`` scene, small cameras): the real renderer,
sim-oracle, offline proposer and planner, and SIGKILL at random points with a resume."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("culvert_vision.sim.robot")

from culvert_vision.app import launch
from culvert_vision.mission.runner import MissionRunner
from culvert_vision.runfolder import read_journal, sha256_file

SCALE = 0.25


def oracle_opts(**kw: object) -> launch.LaunchOptions:
    return launch.LaunchOptions.of(sim="smoke", vlm="sim-oracle", camera_scale=SCALE, **kw)  # type: ignore[arg-type]


def finish(runner) -> dict:  # type: ignore[no-untyped-def,type-arg]
    runner.run()
    return json.loads((runner.run_dir / "findings.json").read_text())


@contextlib.contextmanager
def tiles_on_the_scaled_cameras() -> Iterator[None]:
    """The tiling rule judged on the quarter-scale cameras themselves (not at the rig's own
    resolution, as ``--camera-scale`` runs do), so that the smoke scene has tiles a few mm
    apart taken from one pose for the resume case."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(launch, "scaled_plan_fn", lambda _scale: None)
        yield


@pytest.fixture(scope="module")
def oracle_run(tmp_path_factory: pytest.TempPathFactory) -> MissionRunner:
    """The smoke mission with the sim-oracle, flown to the end (shared: do not write into it)."""
    with tiles_on_the_scaled_cameras():
        runner = launch.start(oracle_opts(), tmp_path_factory.mktemp("oracle"))
        finish(runner)
    return runner


def test_smoke_with_the_oracle_visits_every_reachable_roi_in_ascending_x(
    oracle_run: MissionRunner,
) -> None:
    runner = oracle_run
    doc = json.loads((runner.run_dir / "findings.json").read_text())
    assert doc["summary"]["status"] == "completed" and doc["scene"] == "smoke"
    assert (runner.run_dir / "truth.json").exists() and (runner.run_dir / "mission.json").exists()
    reachable = [f for f in doc["findings"] if f["viewpoint"] and f["viewpoint"]["feasible"]]
    assert reachable, "the oracle sees the smoke scene's defects; some must be reachable"
    for f in reachable:
        assert f["closeups"] and f["label"] in ("Confirmed", "Partially Confirmed", "Not Confirmed")
        for c in f["closeups"]:
            assert sha256_file(runner.run_dir / c["path"]) == c["sha256"]
    for f in doc["findings"]:
        if not f["closeups"]:
            assert f["warnings"], "an ROI without a close-up says why"
    caps = [
        e["event"]["capture"]
        for e in read_journal(runner.run_dir / "journal.jsonl").of_type("capture")
    ]
    for wp in {c["stop_id"][:3] for c in caps}:
        xs = [c["x_m"] for c in caps if c["stop_id"].startswith(wp)]
        assert xs == sorted(xs)
    truth_ids = {
        d["id"] for d in json.loads((runner.run_dir / "truth.json").read_text())["defects"]
    }
    assert len(truth_ids) == 4


def test_a_crash_between_two_closeups_from_one_pose_resumes_to_the_same_findings(
    oracle_run: MissionRunner, tmp_path: Path
) -> None:
    """Tiles a few mm apart are taken from one stop (the second without moving). A crash
    between them: the resumed simulated robot stands where the journal last saw it, so the
    second tile is taken from the pose the uninterrupted mission took it from (walked back
    from its start instead, the base stopped with a fresh stop error, mm off)."""
    from resume_cases import captures, crash_between_closeups_from_one_pose

    want = json.loads((oracle_run.run_dir / "findings.json").read_text())["findings"]
    run_dir = tmp_path / "crash"
    stop_id, x_m = crash_between_closeups_from_one_pose(oracle_run.run_dir, run_dir)
    with tiles_on_the_scaled_cameras():
        doc = finish(launch.resume(run_dir))
    assert doc["summary"]["status"] == "completed"
    caps = captures(run_dir)
    assert caps[stop_id]["x_m"] == x_m, "the next close-up is taken from the same pose"
    assert sorted(caps) == sorted(captures(oracle_run.run_dir)), "no close-up lost or repeated"
    assert doc["findings"] == want


def test_a_vlm_that_fails_every_call_completes_on_the_offline_proposer(
    tmp_path: Path, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    from culvert_vision.mission import testing as T  # noqa: N812

    # a VLM mission's spacing (5 m: two waypoints in smoke); its link fails from the first call
    opts = launch.LaunchOptions.of(sim="smoke", camera_scale=SCALE, waypoint_spacing_m=5.0)
    runner = launch.build_mission(opts, tmp_path / "run").runner
    runner.proposer = T.FailingProposer()
    runner.setup()
    doc = finish(runner)
    assert doc["summary"]["status"] == "completed"
    j = read_journal(runner.run_dir / "journal.jsonl")
    roles = [e["event"]["proposal"]["role"] for e in j.of_type("proposal")]
    assert roles.count("fallback") == 2 and roles.count("primary") == 2
    assert all(f["provenance"]["proposal"]["backend"] != "failing" for f in doc["findings"])


def _cli(out: Path, *args: str) -> subprocess.Popen:  # type: ignore[type-arg]
    cmd = [sys.executable, "-m", "culvert_vision.cli.main", "inspect", *args, "--quiet"]
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    return subprocess.Popen(
        cmd, cwd=out, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env
    )


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def _decisions(doc: dict) -> list:  # type: ignore[type-arg]
    return [
        (
            f["id"],
            f["label"],
            f["box"],
            f["merged_from"],
            f["viewpoint"],
            [(c["path"], c["sha256"]) for c in f["closeups"]],
        )
        for f in doc["findings"]
    ]


@pytest.mark.slow
def test_sigkill_at_random_points_resumes_to_the_same_findings(tmp_path: Path) -> None:
    scale = 0.2
    ref_runner = launch.start(
        launch.LaunchOptions.of(sim="smoke", vlm="sim-oracle", camera_scale=scale), tmp_path / "ref"
    )
    ref = finish(ref_runner)
    ref_dir = ref_runner.run_dir
    n_ref = _lines(ref_dir / "journal.jsonl")
    ref_caps = sorted(
        e["event"]["capture"]["stop_id"]
        for e in read_journal(ref_dir / "journal.jsonl").of_type("capture")
    )

    args = ["--sim", "smoke", "--vlm", "sim-oracle", "--camera-scale", str(scale), "--out", "runs"]
    rng = np.random.default_rng(6)
    for trial, kill_at in enumerate(
        sorted(rng.choice(np.arange(3, n_ref - 2), size=2, replace=False))
    ):
        out = tmp_path / f"kill{trial}"
        out.mkdir()
        p = _cli(out, *args)
        deadline = time.monotonic() + 120
        run_dir = None
        while p.poll() is None and time.monotonic() < deadline:
            dirs = list((out / "runs").glob("*")) if (out / "runs").exists() else []
            if dirs and _lines(dirs[0] / "journal.jsonl") >= kill_at:
                run_dir = dirs[0]
                break
            time.sleep(0.005)
        assert p.poll() is None, (
            f"mission ended before line {kill_at} of {n_ref}: {p.stderr.read() if p.stderr else ''}"
        )
        p.send_signal(signal.SIGKILL)
        p.wait()
        assert run_dir is not None and not (run_dir / "findings.json").exists()
        doc = finish(launch.resume(run_dir))  # a new runner from the files alone
        assert doc["summary"]["status"] == "completed"
        assert _decisions(doc) == _decisions(ref), f"kill at journal line {kill_at}"
        caps = sorted(
            e["event"]["capture"]["stop_id"]
            for e in read_journal(run_dir / "journal.jsonl").of_type("capture")
        )
        assert caps == ref_caps, "no close-up lost or duplicated"
        for png in (run_dir / "closeups").glob("*.png"):
            assert png.stem in ref_caps
