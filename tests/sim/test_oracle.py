"""The sim-oracle proposer and assessor."""

from __future__ import annotations

import numpy as np
import pytest

from culvert_vision.geometry.rig import Rig
from culvert_vision.perception.observation import Camera1Frame
from culvert_vision.sim import Scene, make_sim_robot
from culvert_vision.sim.aim import view_defect
from culvert_vision.sim.oracle import OracleErrorModel, SimOracleAssessor, SimOracleProposer


@pytest.fixture(scope="module")
def frame(smoke: Scene, small_rig: Rig) -> Camera1Frame:
    robot = make_sim_robot(smoke, small_rig, seed=0)
    robot.connect()
    robot.lights.set_flood(True)
    robot.base.move_to(1.0)
    return robot.camera1.capture()


def test_perfect_oracle_proposes_every_visible_defect(smoke: Scene, frame: Camera1Frame) -> None:
    res = SimOracleProposer(smoke, OracleErrorModel(), seed=0).propose(frame)
    assert res.ok and res.latency_s == 45.0
    mask = frame.truth["defect_mask"]  # type: ignore[index]
    visible = {
        smoke.defects[i - 1].id
        for i in np.unique(mask)
        if i > 0 and np.sum(mask == i) >= 0.00015 * mask.size
    }
    assert {r.extra["defect_id"] for r in res.rois} == visible
    assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0, abs=1e-9)
    for r in res.rois:
        d = smoke.defect(r.extra["defect_id"])
        assert r.rationale.startswith(d.phrase)
        H, W = mask.shape
        idx = smoke.defects.index(d) + 1
        ys, xs = np.nonzero(mask == idx)
        x0, y0, x1, y1 = r.box
        inside = (xs >= x0 * W - 1) & (xs <= x1 * W) & (ys >= y0 * H - 1) & (ys <= y1 * H)
        if d.angle_span_rad > np.pi:
            # A ring around the barrel is boxed where it shows best: a sector, mostly defect.
            assert 0.03 < inside.mean() < 0.5
            sub = mask[int(y0 * H) : int(y1 * H), int(x0 * W) : int(x1 * W)]
            assert np.mean(sub == idx) > 0.1
        else:
            # The box is the mask's bounding box (no jitter): every defect pixel lies inside it.
            assert inside.all()


def test_errors_are_reproducible_and_change_the_answer(smoke: Scene, frame: Camera1Frame) -> None:
    em = OracleErrorModel(miss_rate=0.5, false_alarm_rate=2.0, jitter=0.1, confidence_noise=0.1)
    a = SimOracleProposer(smoke, em, seed=5).propose(frame)
    b = SimOracleProposer(smoke, em, seed=5).propose(frame)
    assert [r.box for r in a.rois] == [r.box for r in b.rois]
    perfect = SimOracleProposer(smoke, OracleErrorModel(), seed=5).propose(frame)
    outs = [SimOracleProposer(smoke, em, seed=s).propose(frame) for s in range(12)]
    assert any(any(r.extra["false_alarm"] for r in o.rois) for o in outs)
    n_true = [sum(not r.extra["false_alarm"] for r in o.rois) for o in outs]
    assert min(n_true) < len(perfect.rois)  # some seeds miss something
    fa = [r for o in outs for r in o.rois if r.extra["false_alarm"]]
    H, W = frame.rgb.shape[:2]
    mask = frame.truth["defect_mask"]  # type: ignore[index]
    for r in fa:  # false alarms sit on plain wall
        x0, y0, x1, y1 = r.box
        sub = mask[int(y0 * H) : int(y1 * H) + 1, int(x0 * W) : int(x1 * W) + 1]
        assert np.mean(sub > 0) <= 0.02


def test_oracle_without_truth_returns_a_failure(smoke: Scene, frame: Camera1Frame) -> None:
    from dataclasses import replace

    res = SimOracleProposer(smoke).propose(replace(frame, truth=None))
    assert not res.ok and res.failure is not None and "ground truth" in res.failure.message


def test_assessor_confirms_closeup_and_rejects_false_alarm(smoke: Scene, small_rig: Rig) -> None:
    from culvert_vision.vlm.types import RoiProposal

    d = smoke.defect("D01")  # rust staining at 1:30-3 o'clock, x 2.5-3.2
    robot = make_sim_robot(smoke, small_rig, seed=0, odometry_drift_per_m=0.0, stop_error_m=0.0)
    robot.connect()
    robot.lights.set_flood(True)
    robot.lights.set_inspection(True)
    pan, tilt, x = view_defect(small_rig, smoke, d)
    robot.base.move_to(x)
    robot.pan_tilt.command(pan, tilt)
    cu = robot.camera2.capture()
    hyp = RoiProposal((0.1, 0.1, 0.3, 0.3), "rust staining", 1.0, 0.9, extra={"defect_id": "D01"})
    a = SimOracleAssessor(smoke, seed=0)
    assert a.assess(hyp, [cu]).label == "Confirmed"
    fa = RoiProposal(
        (0.1, 0.1, 0.3, 0.3), "rust", 1.0, 0.5, extra={"defect_id": None, "false_alarm": True}
    )
    assert a.assess(fa, [cu]).label == "Not Confirmed"
    assert a.assess(hyp, []).label == "Not Confirmed"
    flipper = SimOracleAssessor(smoke, OracleErrorModel(assess_flip_rate=1.0), seed=0)
    assert flipper.assess(hyp, [cu]).label != "Confirmed"
