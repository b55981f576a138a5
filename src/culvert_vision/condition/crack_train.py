"""Training of the crack segmenter (PyTorch, the ``[train]`` extra; never imported to run or
test the project): the compact encoder-decoder, its training loop on generated walls
(:mod:`culvert_vision.condition.crackgen`) or on labelled photographs, the choice of the
probability threshold on a held-out split, and the export to ONNX that
:mod:`culvert_vision.condition.crackmodel` runs with onnxruntime."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.condition.crackmodel import THRESHOLD_KEY, model_input
from culvert_vision.errors import UserError

TRAIN_EXTRA_HINT = "pip install 'culvert-vision[train]'"


def require_torch() -> Any:
    """The torch module, or a UserError naming the extra to install."""
    try:
        import torch
    except ImportError:
        raise UserError(f"training a crack model needs PyTorch: {TRAIN_EXTRA_HINT}") from None
    return torch


#: The network's input side must be a multiple of this (a space-to-depth stem and three
#: stride-2 stages).
STRIDE = 16


def build_model(widths: Sequence[int] = (12, 24, 48, 64)) -> Any:
    """The compact encoder-decoder (about 0.15 M parameters), built for speed on a CPU: a
    space-to-depth stem (each 2 x 2 block of pixels becomes 4 channels, so no layer runs at
    full resolution yet no pixel is lost), three stride-2 stages, a decoder that upsamples
    and adds each stage's features (FPN-style, cheaper than concatenation), and a head that
    predicts the 2 x 2 pixels of each half-resolution cell (depth-to-space) so the output has
    the input's full resolution. One probability per pixel (sigmoid inside, so the ONNX file
    outputs probabilities)."""
    torch = require_torch()
    nn = torch.nn

    def block(cin: int, cout: int, stride: int = 1) -> Any:
        return nn.Sequential(
            nn.Conv2d(cin, cout, 3, stride, 1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )

    class CrackNet(nn.Module):  # type: ignore[name-defined]
        def __init__(self, w: Sequence[int]) -> None:
            super().__init__()
            c0, c1, c2, c3 = w
            self.stem = nn.Sequential(block(4, c0), block(c0, c0))  # H/2
            self.down1 = nn.Sequential(block(c0, c1, 2), block(c1, c1))  # H/4
            self.down2 = nn.Sequential(block(c1, c2, 2), block(c2, c2))  # H/8
            self.down3 = nn.Sequential(block(c2, c3, 2), block(c3, c3))  # H/16
            self.lat3 = nn.Conv2d(c3, c2, 1)
            self.up2 = block(c2, c2)
            self.lat2 = nn.Conv2d(c2, c1, 1)
            self.up1 = block(c1, c1)
            self.lat1 = nn.Conv2d(c1, c0, 1)
            self.up0 = block(c0, c0)
            self.head = nn.Conv2d(c0, 4, 1)

        def forward(self, x: Any) -> Any:
            up = nn.functional.interpolate
            e0 = self.stem(nn.functional.pixel_unshuffle(x, 2))
            e1 = self.down1(e0)
            e2 = self.down2(e1)
            e3 = self.down3(e2)
            d2 = self.up2(e2 + up(self.lat3(e3), scale_factor=2.0, mode="nearest"))
            d1 = self.up1(e1 + up(self.lat2(d2), scale_factor=2.0, mode="nearest"))
            d0 = self.up0(e0 + up(self.lat1(d1), scale_factor=2.0, mode="nearest"))
            return torch.sigmoid(nn.functional.pixel_shuffle(self.head(d0), 2))

    return CrackNet(tuple(widths))


def _loss(torch: Any, p: Any, y: Any) -> Any:
    """Binary cross-entropy plus soft Dice (cracks cover a few percent of the pixels)."""
    eps = 1e-6
    bce = torch.nn.functional.binary_cross_entropy(p.clamp(eps, 1 - eps), y)
    inter = (p * y).sum()
    dice = 1 - (2 * inter + 1) / (p.sum() + y.sum() + 1)
    return bce + dice


def _augment(
    rng: np.random.Generator, x: NDArray[np.float32], y: NDArray[np.bool_]
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    k = int(rng.integers(4))
    x, y = np.rot90(x, k), np.rot90(y, k)
    if rng.random() < 0.5:
        x, y = x[:, ::-1], y[:, ::-1]
    return np.ascontiguousarray(x), np.ascontiguousarray(y)


def _crop(
    rng: np.random.Generator, x: NDArray[np.float32], y: NDArray[np.bool_], size: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    H, W = x.shape
    r = int(rng.integers(0, H - size + 1))
    c = int(rng.integers(0, W - size + 1))
    return x[r : r + size, c : c + size], y[r : r + size, c : c + size]


def train_model(
    model: Any,
    pool: list[tuple[NDArray[np.float32], NDArray[np.bool_]]],
    *,
    steps: int,
    batch: int = 12,
    size: int = 160,
    lr: float = 3e-3,
    seed: int = 0,
    refresh: Callable[[np.random.Generator], tuple[NDArray[np.float32], NDArray[np.bool_]]]
    | None = None,
    log: Callable[[str], None] = print,
    time_limit_s: float | None = None,
    checkpoint: Callable[[Any, int], None] | None = None,
    checkpoint_every_s: float = 300.0,
) -> Any:
    """Train ``model`` on random crops (``size`` px, rotated and flipped) of the ``pool`` of
    (normalised input (H, W), mask (H, W)); ``refresh`` draws a new sample that replaces a
    random one of the pool every step (a generator keeps the pool fresh). Adam; the learning
    rate warms up over the first 3 % and then follows a cosine to zero over the run, whose
    length is ``steps`` or ``time_limit_s``, whichever is reached first (so a run cut short
    by its time limit still ends annealed). ``checkpoint(model, step)`` is called every
    ``checkpoint_every_s``."""
    torch = require_torch()
    rng = np.random.default_rng(seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    t0 = time.perf_counter()
    t_saved = t0
    running = 0.0
    for step in range(steps):
        elapsed = time.perf_counter() - t0
        frac = step / steps
        if time_limit_s:
            frac = max(frac, elapsed / time_limit_s)
        if frac >= 1.0:
            log(f"time limit reached at step {step}")
            break
        for g in opt.param_groups:
            g["lr"] = lr * min(1.0, frac / 0.03) * 0.5 * (1 + math.cos(math.pi * frac))
        xs, ys = [], []
        for _ in range(batch):
            x, y = pool[int(rng.integers(len(pool)))]
            x, y = _augment(rng, *_crop(rng, x, y, size))
            xs.append(x)
            ys.append(y)
        xb = torch.from_numpy(np.stack(xs)[:, None].astype(np.float32))
        yb = torch.from_numpy(np.stack(ys)[:, None].astype(np.float32))
        loss = _loss(torch, model(xb), yb)
        opt.zero_grad()
        loss.backward()
        opt.step()
        lv = float(loss.detach())
        running = 0.98 * running + 0.02 * lv if step else lv
        if refresh is not None:
            pool[int(rng.integers(len(pool)))] = refresh(rng)
        if step % 100 == 0 or step == steps - 1:
            log(f"step {step}/{steps} loss {running:.4f} ({elapsed:.0f} s)")
        if checkpoint is not None and time.perf_counter() - t_saved > checkpoint_every_s:
            model.eval()
            checkpoint(model, step)
            model.train()
            t_saved = time.perf_counter()
    model.eval()
    return model


def predict_torch(model: Any, x: NDArray[np.float32]) -> NDArray[np.float32]:
    """The model's probabilities (H, W) for one normalised input (H, W) (padded to a multiple
    of ``STRIDE`` and cropped back)."""
    torch = require_torch()
    H, W = x.shape
    Hp, Wp = -(-H // STRIDE) * STRIDE, -(-W // STRIDE) * STRIDE
    xp = np.pad(x, ((0, Hp - H), (0, Wp - W)), mode="reflect")
    with torch.no_grad():
        p = model(torch.from_numpy(xp[None, None].astype(np.float32)))
    return np.asarray(p[0, 0, :H, :W].numpy(), dtype=np.float32)


def export_onnx(model: Any, path: Path, threshold: float, meta: dict[str, str]) -> Path:
    """Write ``model`` as ONNX (input ``image`` (1, 1, H, W), H and W multiples of 16, output
    ``prob``) with the threshold and provenance in its metadata."""
    torch = require_torch()
    import onnx

    path.parent.mkdir(parents=True, exist_ok=True)
    model.eval()
    dummy = torch.zeros(1, 1, 64, 64)
    torch.onnx.export(
        model,
        (dummy,),
        str(path),
        input_names=["image"],
        output_names=["prob"],
        dynamic_axes={"image": {2: "h", 3: "w"}, "prob": {2: "h", 3: "w"}},
        opset_version=17,
        dynamo=False,
    )
    m = onnx.load(str(path))
    for k, v in {THRESHOLD_KEY: f"{threshold:.4g}", **meta}.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(path))
    return path


def labelled_inputs(
    images: Sequence[NDArray[np.uint8]], masks: Sequence[NDArray[np.bool_]]
) -> list[tuple[NDArray[np.float32], NDArray[np.bool_]]]:
    """(normalised input, mask) pairs of sRGB photographs (H, W, 3) and their masks (H, W)."""
    from culvert_vision.condition.segment import linear_luminance

    return [(model_input(linear_luminance(im)), m) for im, m in zip(images, masks, strict=True)]


def pick_threshold(
    probs: Sequence[NDArray[np.float32]],
    masks: Sequence[NDArray[np.bool_]],
    candidates: Sequence[float] = (0.3, 0.4, 0.5, 0.6, 0.7),
) -> tuple[float, float]:
    """The probability threshold with the best centreline F over held-out images; (threshold,
    F)."""
    from culvert_vision.condition.crackmodel import crack_map_from_prob
    from culvert_vision.condition.crackscore import score_set

    best = (0.5, -1.0)
    for t in candidates:
        preds = [crack_map_from_prob(p, t, "held-out") for p in probs]
        f = score_set(preds, masks).f
        if f > best[1]:
            best = (t, f)
    return best


def shipped_weights() -> Path:
    """The PyTorch weights of the shipped model (beside its ONNX file)."""
    from culvert_vision.condition.crackmodel import SHIPPED_MODEL

    return SHIPPED_MODEL.with_suffix(".pt")


def fine_tune(
    images_dir: Path,
    masks_dir: Path,
    out: Path,
    *,
    minutes: float = 25.0,
    steps: int = 2000,
    holdout_every: int = 5,
    base: Path | None = None,
    threads: int = 2,
    seed: int = 0,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Fine-tune the shipped crack model (or the weights ``base``) on a folder of labelled
    photos: every ``holdout_every``-th image is held out, the rest trained on; the threshold
    is chosen on the held-out images, the model written to ``out`` (ONNX, and its weights
    beside it as ``.pt``), and the held-out figures of the benchmark returned."""
    from culvert_vision.condition.crackmodel import OnnxCrackModel
    from culvert_vision.condition.crackscore import evaluate_images, labelled_pairs, read_pair

    torch = require_torch()
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    if out.suffix.lower() != ".onnx":
        raise UserError(f"--out {out}: the model is written as ONNX, name it FILE.onnx")
    try:  # before training: a folder that cannot be written fails now, not after it
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create its folder ({exc})") from None
    pairs = labelled_pairs(images_dir, masks_dir)
    if len(pairs) < 2 * holdout_every:
        raise UserError(
            f"{len(pairs)} labelled images in {images_dir}: fine-tuning needs at least "
            f"{2 * holdout_every} (every {holdout_every}th is held out to measure it)"
        )
    held = pairs[::holdout_every]
    train = [p for i, p in enumerate(pairs) if i % holdout_every]
    weights = base or shipped_weights()
    if not weights.is_file():
        raise UserError(f"base weights {weights} not found: give --base FILE.pt")
    model = build_model()
    try:
        model.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    except Exception as exc:
        raise UserError(f"{weights} is not crack model weights ({exc})") from None
    log(f"fine-tuning {weights.name} on {len(train)} photos, {len(held)} held out")
    ims, ms = zip(*(read_pair(*p) for p in train), strict=True)
    pool = [_padded(x, m, 160) for x, m in labelled_inputs(ims, ms)]
    train_model(model, pool, steps=steps, lr=1e-3, seed=seed, time_limit_s=minutes * 60, log=log)
    hims, hms = zip(*(read_pair(*p) for p in held), strict=True)
    probs = [predict_torch(model, x) for x, _ in labelled_inputs(hims, hms)]
    threshold, f = pick_threshold(probs, hms)
    log(f"threshold {threshold} (held-out F {f:.3f})")
    torch.save(model.state_dict(), out.with_suffix(".pt"))
    export_onnx(
        model, out, threshold,
        {"trained_on": f"{weights.name} fine-tuned on {images_dir}", "licence": "as the data"},
    )  # fmt: skip
    seg = OnnxCrackModel(out)
    return evaluate_images(seg, [p for p, _ in held], [m for _, m in held])


def _padded(
    x: NDArray[np.float32], m: NDArray[np.bool_], size: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Pad an input and its mask (reflecting, the mask with background) to at least
    ``size`` a side, so that every training crop fits."""
    ph, pw = max(0, size - x.shape[0]), max(0, size - x.shape[1])
    if not (ph or pw):
        return x, m
    return (
        np.pad(x, ((0, ph), (0, pw)), mode="reflect"),
        np.pad(m, ((0, ph), (0, pw))),
    )
