"""The learned stages of the offline proposer and assessor: scikit-learn's boosted trees as
ONNX files run by onnxruntime, the shipped models, and what they achieve on a generated scene
of a seed no stage was trained or tuned on."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from culvert_vision.errors import ModelFileError, UserError
from culvert_vision.perception.offline import learned
from culvert_vision.perception.offline.learned import (
    load_classifier,
    load_model,
    model_path,
    reliability_table,
)

#: Seeds of generated scenes the models were trained on (benchmarks/offline_common.py).
TRAIN_SEEDS = range(1001, 1101)
#: A held-out seed: neither trained on nor used to choose a threshold.
HELD_OUT_SEED = 2006
REPO = Path(__file__).resolve().parents[2]


def _training_tool() -> ModuleType:
    """tools/offline_training.py, which fits and converts the models ([train] extra)."""
    pytest.importorskip("sklearn")
    pytest.importorskip("skl2onnx")
    sys.path.insert(0, str(REPO / "benchmarks"))
    spec = importlib.util.spec_from_file_location(
        "offline_training", REPO / "tools" / "offline_training.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_onnx_file_gives_scikit_learns_probabilities(tmp_path: Path) -> None:
    """The training tool's model, converted and run by onnxruntime, is the model scikit-learn
    fitted: same probabilities on a fixed feature matrix, an interaction learnt, and the
    metadata the runtime reads (features, base rate, check rows) round trip."""
    tool = _training_tool()
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (3000, 3))
    y = ((X[:, 0] > 0) ^ (X[:, 1] > 0.3)).astype(int)  # no single split gets it; x2 is noise
    clf = tool.fit_classifier(X[:2000], y[:2000], max_iter=40)
    path = tmp_path / "m.onnx"
    info = {"bias": 0.0, "trained_on": "synthetic"}
    tool.to_onnx_file(clf, ("a", "b", "noise"), info, X[:5], path)
    m = load_classifier(path)
    assert m.features == ("a", "b", "noise") and m.meta["trained_on"] == "synthetic"
    Xt = rng.uniform(-1.2, 1.2, (500, 3))
    Xt[:3] = [np.nan, np.inf, -np.inf]  # prepared as in training (learned.prepare)
    p_sk = clf.predict_proba(learned.prepare(Xt))[:, 1]
    np.testing.assert_allclose(m.predict_proba(Xt), p_sk, atol=1e-5)
    np.testing.assert_allclose(
        m.predict_proba(np.asarray(m.meta["check"]["X"])), m.meta["check"]["p"], atol=1e-5
    )
    assert float(np.mean((m.predict_proba(X[2000:]) > 0.5) == y[2000:])) > 0.95
    with pytest.raises(ValueError, match=r"\(N, 3\).*a, b, noise"):
        m.predict_proba(np.zeros((3, 5)))


def test_shipped_models_are_the_trained_ones_small_and_of_training_seeds_only() -> None:
    """Each shipped file, run by onnxruntime, reproduces scikit-learn's probabilities on the
    rows the training tool pinned in it (no scikit-learn needed), reads the features the code
    computes, and was trained on training seeds only."""
    from culvert_vision.perception.offline import CLOSEUP_FEATURES, REGION_FEATURES

    for role, names in (("proposer", REGION_FEATURES), ("assessor", CLOSEUP_FEATURES)):
        m = load_model(role, names)
        assert m.features == names
        assert model_path(role).suffix == ".onnx"
        assert model_path(role).stat().st_size < 1 * 2**20
        check = m.meta["check"]
        np.testing.assert_allclose(m.predict_proba(np.asarray(check["X"])), check["p"], atol=1e-5)
        assert m.meta["estimator"] == "HistGradientBoostingClassifier"
        first, last = (int(v) for v in str(m.meta["trained_on"]).rsplit(" ", 1)[1].split("-"))
        assert TRAIN_SEEDS[0] <= first <= last <= TRAIN_SEEDS[-1]
        assert set(m.meta["seeds"]) <= set(TRAIN_SEEDS)
        assert HELD_OUT_SEED not in TRAIN_SEEDS
        p = m.predict_proba(np.zeros((2, len(names))))
        assert np.all((p > 0) & (p < 1)) and np.isfinite(m.bias)
    with pytest.raises(ValueError, match="unknown model role"):
        load_model("planner")


def test_a_missing_corrupt_or_foreign_model_file_is_an_error_naming_it(tmp_path: Path) -> None:
    missing = tmp_path / "proposer_model.onnx"
    with pytest.raises(ModelFileError, match=f"{missing}.*missing.*offline_training"):
        load_classifier(missing)
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(model_path("proposer").read_bytes()[:300])
    with pytest.raises(ModelFileError, match=f"{corrupt}.*not a readable ONNX model"):
        load_classifier(corrupt)
    assert issubclass(ModelFileError, UserError)  # the CLI's exit 2 and one-line message
    onnx = pytest.importorskip("onnx")
    foreign = onnx.load(str(model_path("assessor")))
    del foreign.metadata_props[:]
    path = tmp_path / "foreign.onnx"
    onnx.save(foreign, str(path))
    with pytest.raises(ModelFileError, match=f"{path}.*not a culvert-vision classifier"):
        load_classifier(path)


def test_proposer_with_a_broken_model_file_says_which_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Never a silent fall back to the hand-set scores: the learned stage's file is named."""
    from culvert_vision.perception.offline import OfflineConfig, _proposer_model

    bad = tmp_path / "proposer_model.onnx"
    bad.write_bytes(b"not a model")
    monkeypatch.setattr(learned, "model_path", lambda role: bad)
    load_model.cache_clear()
    try:
        with pytest.raises(ModelFileError, match=str(bad)):
            _proposer_model(OfflineConfig())
        assert _proposer_model(OfflineConfig(learned=False)) is None
    finally:
        load_model.cache_clear()


def test_reliability_table_of_calibrated_probabilities_matches() -> None:
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 1, 20000)
    y = rng.uniform(0, 1, p.size) < p
    rows = reliability_table(p, y, n_bins=5)
    assert len(rows) == 5 and sum(int(r["n"]) for r in rows) == p.size
    for r in rows:
        assert abs(float(r["observed"]) - float(r["mean_predicted"])) < 0.03
    assert learned.expected_calibration_error(p, y) < 0.03
    assert learned.expected_calibration_error(np.full(1000, 0.9), np.zeros(1000)) == pytest.approx(
        0.9
    )


@pytest.mark.slow
def test_held_out_scene_precision_and_confirmed_findings_are_real() -> None:
    """A generated scene of a held-out seed, scored as the mission is scored (ROIs placed on
    the wall by depth fusion, matched with the evaluation's rule). Measured when pinned
    (seed 2006, 8 waypoints, models of issue 16's second round): recall 0.7, precision 0.78,
    assessment accuracy 0.875 (7 of 8), 4 of 4 Confirmed ROIs real; the hand-set stages on
    the same frames: precision 0.31 (the first round's models: recall 0.6, accuracy 0.75)."""
    import dataclasses

    from culvert_vision.config.rig import load_rig
    from culvert_vision.geometry.culvert import wall_point
    from culvert_vision.geometry.wallpatch import WallPatch
    from culvert_vision.mission.analysis import patch_extent
    from culvert_vision.perception.fusion import fuse_box
    from culvert_vision.perception.offline import OfflineAssessor, OfflineProposer
    from culvert_vision.report.evaluation import match_matrix
    from culvert_vision.sim import generate_scene, make_sim_robot
    from culvert_vision.sim.aim import pan_tilt_towards

    scene = generate_scene(HELD_OUT_SEED, length_m=40.0, n_defects=10)
    rig0 = load_rig()
    c2 = rig0.camera2
    rig = dataclasses.replace(rig0, camera2=c2.scaled(c2.width // 4, c2.height // 4))
    robot = make_sim_robot(scene, rig, seed=0)
    robot.connect()
    defects = [
        WallPatch.normalised(d.x_min_m, d.x_max_m, d.angle_start_rad, d.angle_end_rad)
        for d in scene.defects
    ]
    found: set[int] = set()
    hits: dict[str, list[bool]] = {"new": [], "old": []}
    labels: list[tuple[str | None, bool]] = []
    assessor = OfflineAssessor()
    for x in np.arange(0.0, 39.0, 5.0):
        robot.base.move_to(float(x))
        robot.lights.all_off()
        robot.lights.set_flood(True)
        f = robot.camera1.capture()
        assert f.depth is not None
        for key, proposer in (("new", OfflineProposer()), ("old", OfflineProposer(learned=False))):
            for r in proposer.propose(f).rois:
                fused = fuse_box(
                    r.box, f.depth, f.camera, f.T_S_C1, circle=scene.circle_S,
                    water_z_m=scene.water_z_m,
                )  # fmt: skip
                assert fused.outline_S is not None
                e = patch_extent(fused.outline_S, scene.circle_S)
                p = WallPatch.normalised(e.x_min_m, e.x_max_m, e.angle_start_rad, e.angle_end_rad)
                m, _ = match_matrix([p], [p.centre], defects)
                hit = bool(m[0].any())
                hits[key].append(hit)
                if key != "new":
                    continue
                found |= set(np.flatnonzero(m[0]).tolist())
                # Close-up of the ROI's centre from 1.5 m behind it, as the planner would.
                xc, ac = p.centre
                q = wall_point(xc, ac, scene.circle_S)
                pan, tilt = pan_tilt_towards(rig, q, xc - 1.5)
                if not (abs(pan) < rig.pan_limits_rad[1] and abs(tilt) < rig.tilt_limits_rad[1]):
                    continue
                robot.base.move_to(xc - 1.5)
                robot.pan_tilt.command(pan, tilt)
                robot.lights.all_off()
                robot.lights.set_inspection(True)
                res = assessor.assess(r, [robot.camera2.capture()], f)
                labels.append((res.label, hit))
                robot.base.move_to(float(x))
    recall = len(found) / len(defects)
    precision = float(np.mean(hits["new"]))
    ok = [(lb != "Not Confirmed") == hit for lb, hit in labels]
    confirmed = [hit for lb, hit in labels if lb == "Confirmed"]
    assert recall >= 0.5, recall
    assert precision >= 0.6, hits
    assert precision >= float(np.mean(hits["old"])) + 0.2, hits
    assert len(labels) >= 5 and float(np.mean(ok)) >= 0.7, labels
    assert confirmed and float(np.mean(confirmed)) >= 0.75, labels


#: Another held-out seed, for the waypoint spacing: no stage, threshold or spacing was chosen
#: on it (the 2.5 m default was chosen on culvert-110 and seeds 2001-2004).
SPACING_SEED = 2005


@pytest.mark.slow
def test_waypoints_every_2_5_m_find_what_5_m_misses_on_a_held_out_scene() -> None:
    """The offline mission's default spacing (2.5 m): the small dark defects that a 5 m
    spacing sees from one waypoint only, 3.5-5 m ahead in the unlit far end, are found from
    the nearer waypoint, at no cost in precision. Scored as the mission is scored (ROIs placed
    on the wall by depth fusion, the evaluation's matching rule); the 5 m figures come from
    the same frames (every other one), proposed without a previous view (5 m back is too far
    for one). Measured when pinned: seed 2005, 16 waypoints."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.geometry.wallpatch import WallPatch
    from culvert_vision.mission.analysis import patch_extent
    from culvert_vision.perception.fusion import fuse_box
    from culvert_vision.perception.offline import OfflineProposer
    from culvert_vision.report.evaluation import match_matrix
    from culvert_vision.sim import generate_scene, make_sim_robot

    scene = generate_scene(SPACING_SEED, length_m=40.0, n_defects=10)
    robot = make_sim_robot(scene, load_rig(), seed=0)
    robot.connect()
    defects = [
        WallPatch.normalised(d.x_min_m, d.x_max_m, d.angle_start_rad, d.angle_end_rad)
        for d in scene.defects
    ]
    proposer = OfflineProposer()
    found: dict[float, set[int]] = {2.5: set(), 5.0: set()}
    hits: dict[float, list[bool]] = {2.5: [], 5.0: []}
    prev = None
    for k, x in enumerate(np.arange(0.0, 39.0, 2.5)):
        robot.base.move_to(float(x))
        robot.lights.all_off()
        robot.lights.set_flood(True)
        f = robot.camera1.capture()
        assert f.depth is not None
        # As the mission calls it: with the previous waypoint's frame (2.5 m back; at 5 m
        # spacing the previous frame is too far back to count as a second view).
        rois = [(2.5, r) for r in proposer.propose(f, previous=prev).rois]
        prev = f
        if k % 2 == 0:
            rois += [(5.0, r) for r in proposer.propose(f).rois]
        for s, r in rois:
            fused = fuse_box(
                r.box, f.depth, f.camera, f.T_S_C1, circle=scene.circle_S,
                water_z_m=scene.water_z_m,
            )  # fmt: skip
            assert fused.outline_S is not None
            e = patch_extent(fused.outline_S, scene.circle_S)
            p = WallPatch.normalised(e.x_min_m, e.x_max_m, e.angle_start_rad, e.angle_end_rad)
            m, _ = match_matrix([p], [p.centre], defects)
            hits[s].append(bool(m[0].any()))
            found[s] |= set(np.flatnonzero(m[0]).tolist())
    recall = {s: len(v) / len(defects) for s, v in found.items()}
    precision = {s: float(np.mean(v)) for s, v in hits.items()}
    # measured: recall 0.7 (7/10) at 2.5 m, 0.4 at 5 m; precision 0.62 (8/13) and 0.83 (5/6)
    # (the first round's models: 0.8 and 0.4; 0.69 and 0.83)
    assert recall[2.5] >= 0.6, recall
    assert recall[2.5] >= recall[5.0] + 0.2, recall
    assert precision[2.5] >= 0.5, precision


def test_assessor_weighs_the_proposal_but_confirms_only_on_close_up_evidence() -> None:
    """The proposal's confidence shifts the prior (Partially Confirmed may rest on it);
    Confirmed needs the close-up's own evidence, however sure the proposal was."""
    from culvert_vision.core.observation import Camera2Frame
    from culvert_vision.core.ports import RoiProposal
    from culvert_vision.geometry import PinholeCamera
    from culvert_vision.perception.offline import OfflineAssessor

    cam = PinholeCamera(320, 180, 300, 300, 160, 90)
    rng = np.random.default_rng(9)
    plain = np.clip(np.array([120.0, 118.0, 112.0]) + rng.normal(0, 4, (180, 320, 3)), 0, 255)
    c2 = Camera2Frame(
        rgb=plain.astype(np.uint8), camera=cam, pan_rad=0, tilt_rad=0, x_m=0,
        T_S_C2=np.eye(4), stamp_s=0,
    )  # fmt: skip
    a = OfflineAssessor()

    def hyp(conf: float | None) -> RoiProposal:
        return RoiProposal(box=(0.4, 0.4, 0.6, 0.6), rationale="x", follow_up_probability=1.0,
                           confidence=conf)  # fmt: skip

    sure, doubtful, none = (a.assess(hyp(c), [c2]) for c in (0.98, 0.02, None))
    assert sure.label != "Confirmed" and doubtful.label == "Not Confirmed"
    p = none.meta["probability"]
    assert sure.meta["probability"] == doubtful.meta["probability"] == p  # close-up alone
    assert sure.meta["probability_with_proposal"] > p > doubtful.meta["probability_with_proposal"]
    assert none.meta["probability_with_proposal"] == p
