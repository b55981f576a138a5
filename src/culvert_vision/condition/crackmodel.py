"""The close-up crack segmenters behind one interface: the learned model (a compact
encoder-decoder CNN in ONNX, run by onnxruntime on the CPU, tiled over the close-up) and the
Hessian ridge filter of :mod:`culvert_vision.condition.segment`, the fallback when no model is
installed. Both return a :class:`CrackMap`: centreline pixels, the normal across the crack,
the width in px, a component label, the crack pixels, and which segmenter found them.

The shipped model (``models/crack_unet.onnx``) is trained on generated walls only (see
``models/README.md``). A model file that is named but missing or unreadable is a UserError
naming it, never a silent fallback."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from culvert_vision.errors import UserError

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
SHIPPED_MODEL = Path(__file__).with_name("models") / "crack_unet.onnx"
#: Metadata key of the ONNX file holding the probability threshold chosen on held-out images.
THRESHOLD_KEY = "crack_threshold"
RIDGE_NAME = "ridge filter"
#: Tile side (px) of the tiled inference and the overlap kept between tiles.
TILE_PX, OVERLAP_PX = 1024, 32
#: The model's input side is padded to a multiple of this (its total stride).
MODEL_STRIDE = 16


@dataclass(frozen=True)
class CrackMap:
    """Cracks found in an image window of ``shape`` (H, W): centreline pixels ``rc`` (N, 2)
    (row, col), the unit normal across the crack (N, 2) (drow, dcol), the crack's width in px
    there (N,), a component label (N,), the segmenter's name and, where the segmenter has
    them, its crack pixels ``mask`` (H, W) (else :meth:`pixels` paints them from the
    centreline and widths)."""

    rc: NDArray[np.intp]
    normal: F64
    width_px: F64
    label: NDArray[np.intp]
    shape: tuple[int, int]
    segmenter: str
    mask: NDArray[np.bool_] | None = None

    @property
    def centreline(self) -> NDArray[np.bool_]:
        """The centreline pixels as an image (H, W)."""
        out = np.zeros(self.shape, bool)
        out[self.rc[:, 0], self.rc[:, 1]] = True
        return out

    def pixels(self) -> NDArray[np.bool_]:
        """The crack pixels (H, W): the segmenter's, else every pixel within half the width of
        its nearest centreline pixel."""
        if self.mask is not None:
            return self.mask
        if self.rc.shape[0] == 0:
            return np.zeros(self.shape, bool)
        wimg = np.zeros(self.shape)
        wimg[self.rc[:, 0], self.rc[:, 1]] = self.width_px
        d, (ir, ic) = ndi.distance_transform_edt(~self.centreline, return_indices=True)
        return np.asarray(d <= np.maximum(wimg[ir, ic] / 2, 0.5))


class CrackSegmenter(Protocol):
    """What measures a crack: linear luminance (H, W) in, a :class:`CrackMap` out."""

    name: str

    def find(self, L: NDArray[np.floating[Any]], min_length_px: float = 20.0) -> CrackMap: ...


# -- shared geometry of a crack mask ---------------------------------------------------------


def _zs_luts() -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Zhang-Suen thinning: for each 8-neighbour code (bits N, NE, E, SE, S, SW, W, NW), whether
    the pixel is removed in the first and the second sub-iteration."""
    codes = np.arange(256)
    p = (codes[:, None] >> np.arange(8)[None, :]) & 1
    b = p.sum(1)
    a = ((p == 0) & (np.roll(p, -1, axis=1) == 1)).sum(1)
    base = (b >= 2) & (b <= 6) & (a == 1)
    first = base & (p[:, 0] * p[:, 2] * p[:, 4] == 0) & (p[:, 2] * p[:, 4] * p[:, 6] == 0)
    second = base & (p[:, 0] * p[:, 2] * p[:, 6] == 0) & (p[:, 0] * p[:, 4] * p[:, 6] == 0)
    return first, second


_ZS_FIRST, _ZS_SECOND = _zs_luts()
#: Bit k of a pixel's neighbour code is its neighbour in direction k (N, NE, E, SE, S, SW,
#: W, NW): (drow, dcol) offsets.
_ZS_OFFSETS = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))


def _thin(m: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Zhang-Suen thinning of a mask (H, W), on the list of its pixels (flat indices) rather
    than the whole image: each sub-iteration costs the pixels left, not the frame."""
    s = np.pad(np.asarray(m, bool), 1).astype(np.uint8)
    W = s.shape[1]
    flat = s.ravel()
    offsets = np.array([dr * W + dc for dr, dc in _ZS_OFFSETS], np.intp)
    idx = np.flatnonzero(flat)
    for _ in range(200):
        changed = False
        for lut in (_ZS_FIRST, _ZS_SECOND):
            code = np.zeros(idx.size, np.intp)
            for k, o in enumerate(offsets):
                code |= flat[idx + o].astype(np.intp) << k
            kill = lut[code]
            if kill.any():
                flat[idx[kill]] = 0  # all at once: the codes were taken before any removal
                idx = idx[~kill]
                changed = True
        if not changed:
            break
    return s[1:-1, 1:-1].astype(bool)


def skeleton(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The one-pixel centreline (H, W) of a binary mask (Zhang-Suen thinning)."""
    return _thin(np.asarray(mask, bool))


def mask_width_px(mask: NDArray[np.bool_], rc: NDArray[np.intp]) -> F64:
    """The mask's width (px) at centreline pixels ``rc`` (N, 2): twice the distance to the
    nearest background pixel, minus the centre pixel itself (a one-pixel line is 1 px wide)."""
    if rc.shape[0] == 0:
        return np.zeros(0)
    d = ndi.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
    return np.asarray(np.maximum(2.0 * d[rc[:, 0], rc[:, 1]] - 1.0, 1.0), dtype=np.float64)


#: Radius (px) of the centreline neighbourhood whose scatter gives a centreline's direction.
_NORMAL_RADIUS = 3


def centreline_normals(centre: NDArray[np.bool_], rc: NDArray[np.intp]) -> F64:
    """Unit normals (N, 2) (drow, dcol) across a centreline (H, W) at its pixels ``rc``: at
    right angles to the principal direction of the centreline pixels within
    ``_NORMAL_RADIUS`` (their scatter matrix, gathered pixel by pixel: no full-frame
    filter)."""
    if rc.shape[0] == 0:
        return np.zeros((0, 2))
    R = _NORMAL_RADIUS
    c = np.pad(np.asarray(centre, bool), R)
    dr, dc = np.mgrid[-R : R + 1, -R : R + 1]
    inside = dr**2 + dc**2 <= R * R + 1
    dr, dc = dr[inside], dc[inside]
    on = c[rc[:, 0, None] + R + dr, rc[:, 1, None] + R + dc].astype(np.float64)
    fr, fc = dr.astype(np.float64), dc.astype(np.float64)
    n = np.maximum(on.sum(1), 1.0)
    mr, mc = (on * fr).sum(1) / n, (on * fc).sum(1) / n
    srr = (on * fr * fr).sum(1) / n - mr * mr
    scc = (on * fc * fc).sum(1) / n - mc * mc
    src = (on * fr * fc).sum(1) / n - mr * mc
    # The tangent is the scatter's major axis; the normal is at right angles to it.
    theta = 0.5 * np.arctan2(2 * src, srr - scc) + np.pi / 2
    return np.stack([np.cos(theta), np.sin(theta)], -1)


_EIGHT = np.ones((3, 3), bool)


def _component_centrelines(
    mask: NDArray[np.bool_], min_length_px: float
) -> tuple[NDArray[np.intp], F64, NDArray[np.intp], NDArray[np.bool_]]:
    """Centreline pixels (N, 2), normals (N, 2) and labels (N,) of a crack mask (H, W), and
    the crack pixels kept (H, W): centreline pieces shorter than ``min_length_px`` are
    dropped, and the mask components left without one (components with fewer pixels than
    that are dropped before thinning)."""
    lab, n = ndi.label(mask, structure=_EIGHT)
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    big = sizes >= min_length_px
    big[0] = False
    centre = _thin(big[lab])
    clab, cn = ndi.label(centre, structure=_EIGHT)
    ok = np.bincount(clab.ravel(), minlength=cn + 1) >= min_length_px
    ok[0] = False
    ids = (np.cumsum(ok) * ok).astype(np.intp)  # kept pieces numbered 1..
    rr, cc = np.nonzero(ok[clab])
    rc = np.stack([rr, cc], -1).astype(np.intp)
    keep_m = np.zeros(n + 1, bool)
    keep_m[lab[rr, cc]] = True
    keep_m[0] = False
    return rc, centreline_normals(ok[clab], rc), ids[clab[rr, cc]], keep_m[lab]


def crack_map_from_mask(
    mask: NDArray[np.bool_], segmenter: str, min_length_px: float = 20.0
) -> CrackMap:
    """The :class:`CrackMap` of a crack mask (H, W): its centreline, dropping centreline
    components shorter than ``min_length_px``, the mask's widths and the normals there."""
    mask = np.asarray(mask, bool)
    rc, normal, label, kept = _component_centrelines(mask, min_length_px)
    return CrackMap(rc, normal, mask_width_px(mask, rc), label, mask.shape, segmenter, kept)


#: Step (px) of the probability profiles sampled across a crack.
_PROFILE_STEP = 0.5
#: The model's width is its integrated probability across the crack less this (px): the
#: map of a hairline spreads over more pixels than the crack (its features are at half
#: resolution), about as much at any width. Chosen on generated images (the simulator's
#: close-ups of the condition benchmark: widths in mm) and a held-out part of DeepCrack's
#: train split (the share of cracks within 30 % of the mask's median width), never on
#: DeepCrack's test split or CrackForest. A least-squares line fitted on generated walls
#: (drawn width from the integral: 0.86 x integral + 0.25) was tried and not kept: it read
#: fewer generated cracks within 30 % and made sub-pixel hairlines (the integral's floor is
#: about 1.5-2 px, whatever the crack) look resolved (20e's note).
WIDTH_OFFSET_PX = 0.5


def calibrated_width_px(integral_px: F64) -> F64:
    """The crack width (N,) in px from the probability integrated across it (N,):
    less ``WIDTH_OFFSET_PX``, at least 1 px."""
    return np.maximum(np.asarray(integral_px, dtype=np.float64) - WIDTH_OFFSET_PX, 1.0)


def profile_width_px(prob: F32, rc: NDArray[np.intp], normal: F64, mask_width: F64) -> F64:
    """Sub-pixel crack width (N,) at centreline pixels ``rc`` (N, 2): the probability map
    (H, W) integrated along the normal (N, 2) over the crack's own run (where it stays above
    a fifth of its peak at the centre, so a neighbouring crack does not count), reaching out
    to twice the mask's width ``mask_width`` (N,) plus 3 px. A well-calibrated map of a crack
    ``w`` px wide integrates to ``w`` at any width, where the thresholded mask's width moves
    in whole pixels and with the threshold."""
    if rc.shape[0] == 0:
        return np.zeros(0)
    reach = np.clip(mask_width + 3.0, 3.0, 64.0)
    out = np.empty(rc.shape[0])
    # Sampled in groups of similar reach: a wide crack's long profile does not make every
    # hairline's long too.
    for lo, hi in ((0, 6), (6, 12), (12, 24), (24, 65)):
        sel = np.nonzero((reach > lo) & (reach <= hi))[0]
        if sel.size == 0:
            continue
        t = np.arange(-hi, hi + 1e-9, _PROFILE_STEP)
        pts = rc[sel, None, :] + normal[sel, None, :] * t[None, :, None]  # (n, T, 2)
        prof = ndi.map_coordinates(
            prob, [pts[..., 0].ravel(), pts[..., 1].ravel()], order=1, mode="nearest"
        ).reshape(sel.size, t.size)
        mid = t.size // 2
        peak = prof[:, mid - 4 : mid + 5].max(1)
        above = (prof >= 0.2 * peak[:, None]) & (np.abs(t)[None, :] <= reach[sel, None])
        # The run around the centre: no sample below the floor between it and the centre.
        left = np.cumprod(above[:, mid::-1], axis=1)[:, ::-1]
        right = np.cumprod(above[:, mid:], axis=1)
        run = np.concatenate([left[:, :-1], right], axis=1).astype(bool)
        out[sel] = (prof * run).sum(1) * _PROFILE_STEP
    return out


def crack_map_from_prob(
    prob: F32, threshold: float, segmenter: str, min_length_px: float = 20.0
) -> CrackMap:
    """The :class:`CrackMap` of a probability map (H, W) at ``threshold``: the thresholded
    mask's centrelines and normals, the width from the probability across the crack
    (:func:`profile_width_px`, then :func:`calibrated_width_px`)."""
    mask = prob > threshold
    rc, normal, label, kept = _component_centrelines(mask, min_length_px)
    width = np.zeros(0)
    if rc.size:
        reach = _run_width_px(kept, rc, normal)
        width = calibrated_width_px(profile_width_px(prob, rc, normal, reach))
    return CrackMap(rc, normal, width, label, mask.shape, segmenter, kept)


def _run_width_px(mask: NDArray[np.bool_], rc: NDArray[np.intp], normal: F64) -> F64:
    """The mask's (H, W) width (N,) along the normals (N, 2) at centreline pixels ``rc``
    (N, 2): its unbroken run through the centre, sampled every pixel out to 32 px (the
    profiles' reach, without a distance transform of the frame)."""
    t = np.arange(-32.0, 33.0)
    r = np.rint(rc[:, 0, None] + normal[:, 0, None] * t).astype(np.intp)
    c = np.rint(rc[:, 1, None] + normal[:, 1, None] * t).astype(np.intp)
    H, W = mask.shape
    on = mask[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)]
    on &= (r >= 0) & (r < H) & (c >= 0) & (c < W)
    mid = t.size // 2
    left = np.cumprod(on[:, mid::-1], axis=1).sum(1)
    right = np.cumprod(on[:, mid:], axis=1).sum(1)
    return np.maximum(left + right - 1, 1).astype(np.float64)


def mask_width_across_px(mask: NDArray[np.bool_], rc: NDArray[np.intp]) -> F64:
    """The mask's (H, W) width (N,) at its centreline pixels ``rc`` (N, 2) measured across the
    crack: the mask (0/1) integrated along the centreline's normal over its run through the
    centre, sampled every half pixel (:func:`profile_width_px`, the estimator the model's
    width uses on its probability). Unlike twice the distance transform it has no parity: a
    2-px mask reads 2 (2 x EDT - 1 reads 1), a 1-px mask reads 1 (2 x EDT reads 2)."""
    if rc.shape[0] == 0:
        return np.zeros(0)
    centre = np.zeros(mask.shape, bool)
    centre[rc[:, 0], rc[:, 1]] = True
    normal = centreline_normals(centre, rc)
    m = np.asarray(mask, bool)
    w = profile_width_px(m.astype(np.float32), rc, normal, _run_width_px(m, rc, normal))
    return np.asarray(np.maximum(w, 1.0), dtype=np.float64)


# -- the ridge filter, behind the same interface ---------------------------------------------


class RidgeSegmenter:
    """The Hessian ridge filter (:func:`culvert_vision.condition.segment.find_ridges`); width
    from the brightness deficit across the ridge over the crack's ``contrast``."""

    name = RIDGE_NAME

    def __init__(self, contrast: float = 0.9) -> None:
        self.contrast = contrast

    def find(self, L: NDArray[np.floating[Any]], min_length_px: float = 20.0) -> CrackMap:
        from culvert_vision.condition.segment import find_ridges

        rd = find_ridges(L, min_length_px=min_length_px)
        width = np.maximum(rd.deficit_px, 0) / self.contrast
        H, W = np.shape(L)
        return CrackMap(rd.rc, rd.normal, width, rd.label, (H, W), self.name)


# -- the learned model ---------------------------------------------------------------------


def model_input(L: NDArray[np.floating[Any]]) -> F32:
    """The network's input (H, W) float32 from linear luminance (H, W): back to a display
    gamma (cracks are dark detail, which gamma spreads out), centred and scaled by the
    window's own mean and spread, so exposure and the light's level do not matter."""
    g = np.power(np.clip(np.asarray(L, dtype=np.float32), 0, 1), np.float32(1 / 2.2))
    sub = g[::4, ::4]
    mu, sd = float(sub.mean()), float(sub.std())
    return np.asarray((g - np.float32(mu)) / np.float32(sd + 0.02), dtype=np.float32)


class OnnxCrackModel:
    """The learned crack segmenter in an ONNX file, run by onnxruntime on one thread, tiled in
    ``TILE_PX`` tiles with ``OVERLAP_PX`` of context either side."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise UserError(
                f"crack model {self.path}: no such file; give an ONNX file written by "
                "`culvert-vision train crack-model`, or leave out --crack-model"
            )
        try:
            import onnxruntime as ort

            so = ort.SessionOptions()
            so.intra_op_num_threads = threads
            so.inter_op_num_threads = 1
            self._session = ort.InferenceSession(
                str(self.path), so, providers=["CPUExecutionProvider"]
            )
            meta = self._session.get_modelmeta().custom_metadata_map
            self.threshold = float(meta.get(THRESHOLD_KEY, "0.5"))
            self._input = self._session.get_inputs()[0].name
        except ImportError:
            raise UserError(
                "the learned crack model needs onnxruntime: pip install onnxruntime"
            ) from None
        except Exception as exc:  # onnxruntime raises its own types for a corrupt file
            raise UserError(
                f"crack model {self.path} is not a readable ONNX crack model ({exc}); "
                "re-export it with `culvert-vision train crack-model`"
            ) from None
        self.name = f"crack model {self.path.name}"

    def _run(self, x: F32) -> F32:
        H, W = x.shape
        Hp, Wp = -(-H // MODEL_STRIDE) * MODEL_STRIDE, -(-W // MODEL_STRIDE) * MODEL_STRIDE
        xp = np.pad(x, ((0, Hp - H), (0, Wp - W)), mode="reflect")
        out = self._session.run(None, {self._input: xp[None, None]})[0]
        return np.asarray(out[0, 0, :H, :W], dtype=np.float32)

    def probability(self, L: NDArray[np.floating[Any]]) -> F32:
        """Crack probability (H, W) of linear luminance ``L`` (H, W), tile by tile."""
        x = model_input(L)
        H, W = x.shape
        if H <= TILE_PX + 2 * OVERLAP_PX and W <= TILE_PX + 2 * OVERLAP_PX:
            return self._run(x)
        prob = np.empty((H, W), np.float32)
        for r0 in range(0, H, TILE_PX):
            for c0 in range(0, W, TILE_PX):
                ra, ca = max(0, r0 - OVERLAP_PX), max(0, c0 - OVERLAP_PX)
                rb, cb = min(H, r0 + TILE_PX + OVERLAP_PX), min(W, c0 + TILE_PX + OVERLAP_PX)
                p = self._run(x[ra:rb, ca:cb])
                r1, c1 = min(H, r0 + TILE_PX), min(W, c0 + TILE_PX)
                prob[r0:r1, c0:c1] = p[r0 - ra : r1 - ra, c0 - ca : c1 - ca]
        return prob

    def find(self, L: NDArray[np.floating[Any]], min_length_px: float = 20.0) -> CrackMap:
        return crack_map_from_prob(self.probability(L), self.threshold, self.name, min_length_px)


_CACHE: dict[tuple[str, float], OnnxCrackModel] = {}
_LOCK = threading.Lock()


def crack_segmenter(model: str | Path | None = None, contrast: float = 0.9) -> CrackSegmenter:
    """The segmenter that measures cracks: the model file ``model`` when given (a UserError
    when it is missing or unreadable), else the shipped model when it and onnxruntime are
    installed, else the ridge filter (``model="ridge"`` asks for it). Loaded sessions are
    kept per file."""
    if model is not None and str(model) == "ridge":
        return RidgeSegmenter(contrast)
    if model is None:
        if not SHIPPED_MODEL.is_file():
            return RidgeSegmenter(contrast)
        try:
            import onnxruntime  # noqa: F401
        except ImportError:
            return RidgeSegmenter(contrast)
        model = SHIPPED_MODEL
    p = Path(model).resolve()
    key = (str(p), p.stat().st_mtime if p.is_file() else 0.0)
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = OnnxCrackModel(p)
        return _CACHE[key]
