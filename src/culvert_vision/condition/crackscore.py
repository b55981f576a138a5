"""Scores of a crack segmenter against hand-drawn crack masks, as the crack-segmentation
literature measures them: centreline precision, recall and F at a pixel tolerance (a
predicted centreline pixel is right when it lies within ``tol_px`` of the mask, a mask
centreline pixel is found when a predicted centreline lies within ``tol_px``; counts summed
over the set at one fixed threshold, ODS-style), image-level detection, false crack length on
crack-free crops, and the crack width in px against the mask's. The mask's width is given
three ways (:data:`WIDTH_REFERENCES`): across the crack along the centreline's normal (the
headline: sub-pixel, no parity, the estimator the model's width uses), twice the distance
transform on the centreline (exact for even widths, 1 px wide for odd ones) and that minus
the centre pixel (exact for odd widths, 1 px short for even ones). Pure numpy/SciPy; the benchmark
(``benchmarks/real_images.py``) and ``culvert-vision evaluate-images`` both use it."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from culvert_vision.condition.crackmodel import (
    CrackMap,
    mask_width_across_px,
    mask_width_px,
    skeleton,
)

#: A crack (mask component) counts when its centreline is at least this long (px).
MIN_CRACK_PX = 20
#: A width is right when within this share of the mask's median width.
WIDTH_TOLERANCE = 0.30
#: The mask's width references, in the order :attr:`ImageScore.widths` holds them: across the
#: crack (the headline), 2 x EDT on the centreline, 2 x EDT - 1.
WIDTH_REFERENCES = ("across", "2edt", "2edt_minus_1")


@dataclass
class ImageScore:
    """Counts of one image: predicted centreline pixels and those near the mask, mask
    centreline pixels and those found, and per crack (mask component) the mask's median
    widths (one per :data:`WIDTH_REFERENCES`) and the predicted one (None: nothing
    predicted on it)."""

    n_pred: int
    n_pred_ok: int
    n_true: int
    n_true_found: int
    has_crack: bool
    detected: bool
    widths: list[tuple[tuple[float, float, float], float | None]] = field(default_factory=list)


def _within(a: NDArray[np.bool_], tol_px: float) -> NDArray[np.bool_]:
    """Pixels within ``tol_px`` of a True pixel of ``a`` (H, W)."""
    if not a.any():
        return np.zeros(a.shape, bool)
    return np.asarray(ndi.distance_transform_edt(~a) <= tol_px)


def score_image(pred: CrackMap, mask: NDArray[np.bool_], tol_px: float = 2.0) -> ImageScore:
    """The counts of one prediction against its mask (H, W), nonzero = crack."""
    mask = np.asarray(mask, bool)
    if pred.shape != mask.shape:
        raise ValueError(f"prediction {pred.shape} and mask {mask.shape} differ in shape")
    pc = pred.centreline
    tc = skeleton(mask)
    n_pred = int(pc.sum())
    n_pred_ok = int((pc & _within(mask, tol_px)).sum())
    n_true = int(tc.sum())
    n_true_found = int((tc & _within(pc, tol_px)).sum())
    return ImageScore(
        n_pred,
        n_pred_ok,
        n_true,
        n_true_found,
        has_crack=n_true >= MIN_CRACK_PX,
        detected=n_pred >= MIN_CRACK_PX,
        widths=_crack_widths(pred, mask, tc, tol_px),
    )


def _crack_widths(
    pred: CrackMap, mask: NDArray[np.bool_], tc: NDArray[np.bool_], tol_px: float
) -> list[tuple[tuple[float, float, float], float | None]]:
    """Per crack of the mask (components with a centreline of ``MIN_CRACK_PX``): its median
    widths (:data:`WIDTH_REFERENCES`) and the median width predicted on the centreline
    pixels nearest to it (fewer than 5 of them: None)."""
    lab, n = ndi.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return []
    rr, cc = np.nonzero(tc)
    rc = np.stack([rr, cc], -1)
    w_edt1 = mask_width_px(mask, rc)  # 2 x EDT - 1 (a mask pixel's EDT is at least 1)
    w_across = mask_width_across_px(mask, rc)
    lab_true = lab[rr, cc]
    d, (ir, ic) = ndi.distance_transform_edt(lab == 0, return_indices=True)
    prc = pred.rc
    if prc.shape[0]:
        near = d[prc[:, 0], prc[:, 1]] <= tol_px
        lab_pred = np.where(near, lab[ir[prc[:, 0], prc[:, 1]], ic[prc[:, 0], prc[:, 1]]], 0)
    else:
        lab_pred = np.zeros(0, np.intp)
    out: list[tuple[tuple[float, float, float], float | None]] = []
    for k in range(1, n + 1):
        sel = lab_true == k
        if sel.sum() < MIN_CRACK_PX:
            continue
        wp = pred.width_px[lab_pred == k]
        e1 = float(np.median(w_edt1[sel]))
        refs = (float(np.median(w_across[sel])), e1 + 1.0, e1)
        out.append((refs, float(np.median(wp)) if wp.size >= 5 else None))
    return out


@dataclass(frozen=True)
class SetScore:
    """Figures of a set of images (see the module doc)."""

    images: int
    precision: float
    recall: float
    f: float
    detection: float  # share of images with a crack where one was found
    cracks: int
    width_within_30pct: float  # share of the cracks whose predicted width is within 30 %
    width_median_rel_error: float  # median |predicted - mask| / mask over measured cracks
    cracks_measured: int
    # The same share against the other references (WIDTH_REFERENCES): 2 x EDT, 2 x EDT - 1.
    width_within_30pct_2edt: float = float("nan")
    width_within_30pct_2edt_minus_1: float = float("nan")

    def to_json(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _ratio(a: float, b: float) -> float:
    return a / b if b else float("nan")


def summarise(scores: Sequence[ImageScore]) -> SetScore:
    """The set's figures from its images' counts (summed, then divided: ODS at one threshold)."""
    p = _ratio(sum(s.n_pred_ok for s in scores), sum(s.n_pred for s in scores))
    r = _ratio(sum(s.n_true_found for s in scores), sum(s.n_true for s in scores))
    p = 0.0 if np.isnan(p) else p
    r = 0.0 if np.isnan(r) else r
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    cracked = [s for s in scores if s.has_crack]
    det = _ratio(sum(s.detected for s in cracked), len(cracked))
    widths = [w for s in scores for w in s.widths]

    def errors(j: int) -> list[float]:
        return [abs(wp - refs[j]) / refs[j] for refs, wp in widths if wp is not None]

    def within(j: int) -> float:
        return _ratio(sum(e <= WIDTH_TOLERANCE for e in errors(j)), len(widths))

    errs = errors(0)
    return SetScore(
        len(scores),
        p,
        r,
        f,
        det,
        len(widths),
        within(0),
        float(np.median(errs)) if errs else float("nan"),
        len(errs),
        within(1),
        within(2),
    )


def score_set(
    preds: Sequence[CrackMap], masks: Sequence[NDArray[np.bool_]], tol_px: float = 2.0
) -> SetScore:
    """The set's figures of predictions against masks, image by image."""
    return summarise([score_image(p, m, tol_px) for p, m in zip(preds, masks, strict=True)])


def crack_free_crops(
    mask: NDArray[np.bool_], size: int = 128, margin_px: int = 10
) -> list[tuple[int, int]]:
    """Top-left corners (row, col) of the ``size`` crops on a grid over the image that hold no
    crack pixel within ``margin_px``."""
    near = ndi.binary_dilation(np.asarray(mask, bool), iterations=margin_px)
    H, W = near.shape
    out = []
    for r in range(0, H - size + 1, size):
        for c in range(0, W - size + 1, size):
            if not near[r : r + size, c : c + size].any():
                out.append((r, c))
    return out


@dataclass(frozen=True)
class FalseCracks:
    """What a segmenter finds on crack-free crops: the crops, the share with a crack found,
    and the centreline length found (px) per crop and per megapixel."""

    crops: int
    share_with_crack: float
    px_per_crop: float
    px_per_mpx: float

    def to_json(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def false_cracks(
    find: Callable[[NDArray[np.uint8]], CrackMap],
    images: Sequence[NDArray[np.uint8]],
    masks: Sequence[NDArray[np.bool_]],
    size: int = 128,
) -> FalseCracks:
    """Run ``find`` (sRGB (h, w, 3) -> CrackMap) on every crack-free crop of the images."""
    lengths = []
    for im, m in zip(images, masks, strict=True):
        for r, c in crack_free_crops(m, size):
            lengths.append(int(find(im[r : r + size, c : c + size]).rc.shape[0]))
    n = len(lengths)
    tot = float(sum(lengths))
    return FalseCracks(
        n,
        _ratio(sum(v > 0 for v in lengths), n),
        _ratio(tot, n),
        _ratio(tot, n * size * size / 1e6),
    )


IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")


def labelled_pairs(images_dir: Path, masks_dir: Path) -> list[tuple[Path, Path]]:
    """(image, mask) paths of every image in ``images_dir`` with a mask PNG of the same stem
    in ``masks_dir``, sorted by name; a UserError when a folder is missing or no image has a
    mask (the message names the folder and what it expects)."""
    from culvert_vision.errors import UserError

    for d, what in ((images_dir, "images"), (masks_dir, "masks")):
        if not d.is_dir():
            raise UserError(f"{what} folder {d} does not exist")
    masks = {p.stem: p for p in masks_dir.iterdir() if p.suffix.lower() == ".png"}
    pairs = [
        (p, masks[p.stem])
        for p in sorted(images_dir.iterdir())
        if p.suffix.lower() in IMAGE_SUFFIXES and p.stem in masks
    ]
    if not pairs:
        raise UserError(
            f"no image in {images_dir} has a mask in {masks_dir}: masks are PNGs of the same "
            "stem as their image (IMG_0001.jpg -> IMG_0001.png), nonzero = crack"
        )
    return pairs


def read_image(path: Path) -> NDArray[np.uint8]:
    """The sRGB image (H, W, 3) uint8 of a photo; a UserError naming an unreadable file."""
    from PIL import Image, UnidentifiedImageError

    from culvert_vision.errors import UserError

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError) as exc:
        raise UserError(f"cannot read image {path}: {exc}") from None


def read_pair(image: Path, mask: Path) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """The sRGB image (H, W, 3) uint8 and its mask (H, W) bool (nonzero = crack); a UserError
    naming the file when one cannot be read or their sizes differ."""
    from PIL import Image, UnidentifiedImageError

    from culvert_vision.errors import UserError

    try:
        with Image.open(image) as im:
            rgb = np.asarray(im.convert("RGB"))
        with Image.open(mask) as mm:
            m = np.asarray(mm.convert("L")) > 0
    except (OSError, UnidentifiedImageError) as exc:
        raise UserError(f"cannot read {image} or its mask {mask}: {exc}") from None
    if m.shape != rgb.shape[:2]:
        raise UserError(
            f"mask {mask} is {m.shape[1]} x {m.shape[0]} px, its image {image} "
            f"{rgb.shape[1]} x {rgb.shape[0]}: a mask must have its image's size"
        )
    return rgb, m


def read_yolo_boxes(path: Path, shape: tuple[int, int]) -> list[tuple[int, int, int, int]]:
    """Crack boxes (class 0) of a YOLO label file as pixel (r0, c0, r1, c1) in an image of
    ``shape`` (H, W); a missing file is no box. A UserError names a malformed line."""
    from culvert_vision.errors import UserError

    if not path.is_file():
        return []
    H, W = shape
    out = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            k, cx, cy, w, h = (float(v) for v in line.split()[:5])
        except ValueError:
            raise UserError(
                f"{path}:{i}: a YOLO box is 'class cx cy w h' in [0, 1], got {line!r}"
            ) from None
        if int(k) != 0:
            continue
        out.append(
            (
                max(0, int((cy - h / 2) * H)),
                max(0, int((cx - w / 2) * W)),
                min(H, int(np.ceil((cy + h / 2) * H))),
                min(W, int(np.ceil((cx + w / 2) * W))),
            )
        )
    return out


@dataclass
class BoxCounts:
    """Boxes and those with a crack found in them; crack components found and those that lie
    in a box (most of their centreline)."""

    boxes: int = 0
    boxes_found: int = 0
    cracks: int = 0
    cracks_in_box: int = 0

    def add(self, pred: CrackMap, boxes: Sequence[tuple[int, int, int, int]]) -> None:
        inbox = np.zeros(pred.shape, bool)
        for r0, c0, r1, c1 in boxes:
            inbox[r0:r1, c0:c1] = True
            sub = pred.rc[
                (pred.rc[:, 0] >= r0) & (pred.rc[:, 0] < r1)
                & (pred.rc[:, 1] >= c0) & (pred.rc[:, 1] < c1)
            ]  # fmt: skip
            self.boxes += 1
            self.boxes_found += int(sub.shape[0] >= MIN_CRACK_PX // 2)
        for k in np.unique(pred.label):
            sel = pred.rc[pred.label == k]
            self.cracks += 1
            self.cracks_in_box += int(inbox[sel[:, 0], sel[:, 1]].mean() >= 0.5)

    def to_json(self) -> dict[str, Any]:
        return {
            "boxes": self.boxes,
            "box_recall": round(_ratio(self.boxes_found, self.boxes), 4),
            "cracks_found": self.cracks,
            "crack_precision": round(_ratio(self.cracks_in_box, self.cracks), 4),
        }


def evaluate_images(
    segmenter: Any,
    images: Sequence[Path],
    masks: Sequence[Path | None],
    boxes: Sequence[Path | None] | None = None,
    save_predictions: Path | None = None,
    crop_px: int = 128,
) -> dict[str, Any]:
    """Every figure of the module for a folder of labelled photos run through ``segmenter``
    (a :class:`~culvert_vision.condition.crackmodel.CrackSegmenter`): the set's centreline
    scores and widths (images with a mask), false cracks on crack-free crops, box recall and
    precision (images with a YOLO box file), CPU seconds per megapixel; with ``save_predictions``
    each image's crack pixels as ``<stem>.png`` there (255 = crack)."""
    import time

    from PIL import Image

    from culvert_vision.condition.segment import linear_luminance

    def find(rgb: NDArray[np.uint8]) -> CrackMap:
        return segmenter.find(linear_luminance(rgb))

    if save_predictions is not None:
        save_predictions.mkdir(parents=True, exist_ok=True)
    scores: list[ImageScore] = []
    crops_im: list[NDArray[np.uint8]] = []
    crops_m: list[NDArray[np.bool_]] = []
    bc = BoxCounts()
    t_total, mpx = 0.0, 0.0
    for i, img_path in enumerate(images):
        mp = masks[i]
        rgb, m = read_pair(img_path, mp) if mp is not None else (read_image(img_path), None)
        t0 = time.process_time()  # CPU time: the one-core figure, whatever the machine's load
        pred = find(rgb)
        t_total += time.process_time() - t0
        mpx += rgb.shape[0] * rgb.shape[1] / 1e6
        if m is not None:
            scores.append(score_image(pred, m))
            crops_im.append(rgb)
            crops_m.append(m)
        bp = boxes[i] if boxes is not None else None
        if bp is not None:
            bc.add(pred, read_yolo_boxes(bp, rgb.shape[:2]))
        if save_predictions is not None:
            out = (pred.pixels() * 255).astype(np.uint8)
            Image.fromarray(out).save(save_predictions / f"{img_path.stem}.png")
    result: dict[str, Any] = {
        "segmenter": getattr(segmenter, "name", "?"),
        "images": len(images),
        "s_per_mpx": round(t_total / mpx, 4) if mpx else None,
    }
    if scores:
        result.update(summarise(scores).to_json())
        result["false_cracks"] = false_cracks(find, crops_im, crops_m, crop_px).to_json()
    if boxes is not None:
        result["boxes"] = bc.to_json()
    return result
