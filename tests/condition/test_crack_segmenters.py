"""The crack segmenters behind one interface (the learned ONNX model and the ridge filter),
the scores of the real-photo benchmark, and the model file's errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from culvert_vision.condition.crackgen import generate_sample
from culvert_vision.condition.crackmodel import (
    SHIPPED_MODEL,
    OnnxCrackModel,
    RidgeSegmenter,
    calibrated_width_px,
    crack_map_from_mask,
    crack_map_from_prob,
    crack_segmenter,
    mask_width_across_px,
    mask_width_px,
    profile_width_px,
    skeleton,
)
from culvert_vision.condition.crackscore import score_image, score_set
from culvert_vision.condition.segment import linear_luminance
from culvert_vision.errors import UserError

DEEPCRACK = Path("/work/shared/data/real-cracks/deepcrack/train")
#: (name, window (r0, c0, r1, c1)) of a DeepCrack train photo: a crack, and wall without one.
CRACKED = ("11111", (0, 0, 192, 192))
CRACK_FREE = ("11111", (0, 352, 128, 480))


def _bar(width: int, shape: tuple[int, int] = (64, 96), row: int = 30) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[row - width // 2 : row - width // 2 + width, 10:86] = True
    return m


@pytest.mark.parametrize("width", [1, 3, 7, 11])
def test_a_bar_of_known_width_has_a_one_pixel_centreline_and_that_width(width: int) -> None:
    m = _bar(width)
    cm = crack_map_from_mask(m, "test")
    assert cm.rc.shape[0] >= 60
    assert set(np.unique(cm.rc[:, 0])) <= {30 - width // 2 + (width - 1) // 2, 30}
    assert np.median(cm.width_px) == pytest.approx(width, abs=0.5)
    # The normal of a horizontal bar points along the rows.
    assert np.median(np.abs(cm.normal[:, 0])) > 0.95


def _soft_bar(width: float, centre: float, shape: tuple[int, int] = (64, 96)) -> np.ndarray:
    """A probability map (H, W) of a horizontal crack ``width`` px wide (partial coverage at
    its edges) centred on row ``centre``, columns 10-85."""
    rows = np.arange(shape[0])[:, None] + 0.5
    lo, hi = centre - width / 2, centre + width / 2
    cover = np.clip(np.minimum(rows + 0.5, hi) - np.maximum(rows - 0.5, lo), 0, 1)
    p = np.zeros(shape, np.float32)
    p[:, 10:86] = cover
    return p


@pytest.mark.parametrize("width", [1.0, 2.5, 4.0, 6.5, 13.0])
def test_the_probability_profile_gives_a_sub_pixel_width(width: float) -> None:
    prob = _soft_bar(width, 30.5)
    cm = crack_map_from_prob(prob, 0.45, "test")
    assert cm.rc.shape[0] >= 60
    w = profile_width_px(prob, cm.rc, cm.normal, np.full(cm.rc.shape[0], width))
    assert np.median(w) == pytest.approx(width, abs=0.1)
    assert np.median(cm.width_px) == pytest.approx(calibrated_width_px(np.array(width)), abs=0.1)


@pytest.mark.parametrize("width", [1, 2, 3, 4, 7, 8])
def test_the_mask_width_across_the_crack_has_no_parity(width: int) -> None:
    # Twice the distance transform is exact for even widths and 1 px wide for odd ones; less
    # the centre pixel it is exact for odd ones and 1 px short for even ones. Across the
    # crack the mask reads its width at both parities, straight or at a slant.
    m = _bar(width)
    rc = np.argwhere(skeleton(m))
    rc = rc[(rc[:, 1] > 15) & (rc[:, 1] < 80)]
    assert np.median(mask_width_across_px(m, rc)) == pytest.approx(width, abs=0.1)
    assert np.median(mask_width_px(m, rc)) == pytest.approx(width - (width % 2 == 0), abs=0.01)
    from scipy import ndimage as ndi

    tilted = ndi.rotate(m.astype(float), 30, reshape=False, order=1) > 0.5
    rt = np.argwhere(skeleton(tilted))
    mid = (np.abs(rt[:, 1] - 48) < 20) & (np.abs(rt[:, 0] - 32) < 12)
    assert np.median(mask_width_across_px(tilted, rt[mid])) == pytest.approx(width, abs=0.6)


def test_the_score_gives_the_share_under_every_width_reference() -> None:
    m = _bar(4)
    s = score_set([crack_map_from_mask(m, "test")], [m])
    # The mask's own map reads 2 x EDT - 1 = 3 px: exact against that reference, 25 % short
    # of 2 x EDT and across the crack (4 px), within the 30 % tolerance of both.
    assert s.width_within_30pct_2edt_minus_1 == 1.0
    assert s.width_within_30pct_2edt == 1.0 and s.width_within_30pct == 1.0
    assert s.width_median_rel_error == pytest.approx(0.25, abs=0.03)
    m2 = _bar(2)
    s2 = score_set([crack_map_from_mask(m2, "test")], [m2])
    assert s2.width_within_30pct_2edt_minus_1 == 1.0 and s2.width_within_30pct == 0.0


def test_a_neighbouring_crack_does_not_widen_a_crack() -> None:
    prob = np.maximum(_soft_bar(3.0, 20.5), _soft_bar(6.0, 29.5))  # 3.5 px of wall between
    cm = crack_map_from_prob(prob, 0.5, "test")
    near_thin = np.abs(cm.rc[:, 0] - 20) <= 1
    assert near_thin.sum() >= 60 and cm.label.max() == 2
    w = profile_width_px(prob, cm.rc, cm.normal, np.full(cm.rc.shape[0], 6.0))
    assert np.median(w[near_thin]) == pytest.approx(3.0, abs=0.15)
    assert np.median(w[~near_thin]) == pytest.approx(6.0, abs=0.15)


def test_a_perfect_prediction_scores_one_and_a_shifted_one_zero() -> None:
    m = _bar(5)
    perfect = crack_map_from_mask(m, "test")
    s = score_set([perfect], [m])
    assert s.precision == pytest.approx(1.0) and s.recall == pytest.approx(1.0)
    assert s.width_within_30pct == 1.0
    far = crack_map_from_mask(_bar(5, row=45), "test")
    s2 = score_image(far, m)
    assert s2.n_pred_ok == 0 and s2.n_true_found == 0


def test_skeleton_of_two_crossing_lines_stays_connected() -> None:
    m = _bar(5) | np.rot90(_bar(5, (96, 64)))[:64, :96]
    sk = skeleton(m)
    from scipy import ndimage as ndi

    assert ndi.label(sk, structure=np.ones((3, 3)))[1] == 1
    assert mask_width_px(m, np.argwhere(sk)[:5]).min() >= 1.0


def test_generated_walls_are_seeded_and_drawn_to_the_cracks_width() -> None:
    a, ma = generate_sample(np.random.default_rng(3), 96, p_crack=1.0)
    b, mb = generate_sample(np.random.default_rng(3), 96, p_crack=1.0)
    assert np.array_equal(a, b) and np.array_equal(ma, mb)
    assert a.dtype == np.uint8 and a.shape == (96, 96) and ma.any()
    # Cracks are darker than the wall beside them (a ring 4 px wide around the mask).
    from scipy import ndimage as ndi

    darker = 0
    for seed in range(6):
        g, m = generate_sample(np.random.default_rng(seed), 128, p_crack=1.0)
        ring = ndi.binary_dilation(m, iterations=4) & ~m
        darker += int(g[m].mean() < g[ring].mean())
    assert darker >= 5
    _, mc = generate_sample(np.random.default_rng(4), 96, p_crack=0.0)
    assert not mc.any()


def test_a_missing_or_corrupt_model_file_is_a_user_error_naming_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.onnx"
    with pytest.raises(UserError, match=r"nope\.onnx"):
        crack_segmenter(missing)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not an onnx file")
    with pytest.raises(UserError, match=r"bad\.onnx"):
        OnnxCrackModel(bad)


def test_ridge_is_asked_for_by_name() -> None:
    assert isinstance(crack_segmenter("ridge"), RidgeSegmenter)


def _real_crop(name: str, window: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    from culvert_vision.condition.crackscore import read_pair

    rgb, m = read_pair(DEEPCRACK / "images" / f"{name}.jpg", DEEPCRACK / "masks" / f"{name}.png")
    r0, c0, r1, c1 = window
    return rgb[r0:r1, c0:c1], m[r0:r1, c0:c1]


@pytest.mark.skipif(
    not (SHIPPED_MODEL.is_file() and DEEPCRACK.is_dir()), reason="model or shared data absent"
)
def test_the_shipped_model_finds_a_real_crack_where_the_mask_is_and_none_off_it() -> None:
    pytest.importorskip("onnxruntime")
    seg = crack_segmenter()
    assert isinstance(seg, OnnxCrackModel)
    rgb, m = _real_crop(*CRACKED)
    cm = seg.find(linear_luminance(rgb))
    s = score_image(cm, m)
    assert cm.segmenter.startswith("crack model")
    assert s.detected and s.n_pred_ok / s.n_pred > 0.7 and s.n_true_found / s.n_true > 0.5
    rgb0, m0 = _real_crop(*CRACK_FREE)
    assert not m0.any()
    assert seg.find(linear_luminance(rgb0)).rc.shape[0] == 0


def test_onnx_matches_pytorch(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("onnx")
    from culvert_vision.condition.crack_train import build_model, export_onnx, predict_torch
    from culvert_vision.condition.crackmodel import model_input

    torch.manual_seed(0)
    model = build_model().eval()
    path = export_onnx(model, tmp_path / "m.onnx", 0.4, {"trained_on": "nothing"})
    g, _ = generate_sample(np.random.default_rng(0), 96, p_crack=1.0)
    L = linear_luminance(np.repeat(g[..., None], 3, axis=2))[:90, :84]
    onnx_model = OnnxCrackModel(path)
    assert onnx_model.threshold == pytest.approx(0.4)
    p_onnx = onnx_model.probability(L)
    p_torch = predict_torch(model, model_input(L))
    assert p_onnx.shape == (90, 84)
    assert np.abs(p_onnx - p_torch).max() < 1e-4
