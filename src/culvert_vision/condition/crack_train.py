"""Training of the crack segmenter (PyTorch, the ``[train]`` extra; never imported to run or
test the project): the compact encoder-decoder, its training loop on generated walls
(:mod:`culvert_vision.condition.crackgen`) or on labelled photographs, the choice of the
probability threshold on a held-out split, and the export to ONNX that
:mod:`culvert_vision.condition.crackmodel` runs with onnxruntime."""

from __future__ import annotations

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


def build_model(widths: Sequence[int] = (8, 16, 32, 64)) -> Any:
    """The compact U-Net (about 0.2 M parameters): a full-resolution stem, three stride-2
    stages, and a decoder that upsamples and merges each stage's features; one probability
    per pixel (sigmoid inside, so the ONNX file outputs probabilities)."""
    torch = require_torch()
    nn = torch.nn

    def block(cin: int, cout: int, stride: int = 1) -> Any:
        return nn.Sequential(
            nn.Conv2d(cin, cout, 3, stride, 1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )

    class CrackUNet(nn.Module):  # type: ignore[name-defined]
        def __init__(self, w: Sequence[int]) -> None:
            super().__init__()
            c0, c1, c2, c3 = w
            self.stem = block(1, c0)
            self.down1 = nn.Sequential(block(c0, c1, 2), block(c1, c1))
            self.down2 = nn.Sequential(block(c1, c2, 2), block(c2, c2))
            self.down3 = nn.Sequential(block(c2, c3, 2), block(c3, c3))
            self.up2 = block(c3 + c2, c2)
            self.up1 = block(c2 + c1, c1)
            self.up0 = block(c1 + c0, c0)
            self.head = nn.Conv2d(c0, 1, 1)

        def forward(self, x: Any) -> Any:
            up = nn.functional.interpolate
            e0 = self.stem(x)
            e1 = self.down1(e0)
            e2 = self.down2(e1)
            e3 = self.down3(e2)
            d2 = self.up2(torch.cat([up(e3, scale_factor=2.0, mode="nearest"), e2], 1))
            d1 = self.up1(torch.cat([up(d2, scale_factor=2.0, mode="nearest"), e1], 1))
            d0 = self.up0(torch.cat([up(d1, scale_factor=2.0, mode="nearest"), e0], 1))
            return torch.sigmoid(self.head(d0))

    return CrackUNet(tuple(widths))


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
) -> Any:
    """Train ``model`` on random crops (``size`` px, rotated and flipped) of the ``pool`` of
    (normalised input (H, W), mask (H, W)); ``refresh`` draws a new sample that replaces a
    random one of the pool every step (a generator keeps the pool fresh). Adam with a cosine
    learning rate; stops at ``steps`` or ``time_limit_s``."""
    torch = require_torch()
    rng = np.random.default_rng(seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    model.train()
    t0 = time.perf_counter()
    running = 0.0
    for step in range(steps):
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
        sched.step()
        lv = float(loss.detach())
        running = 0.98 * running + 0.02 * lv if step else lv
        if refresh is not None:
            pool[int(rng.integers(len(pool)))] = refresh(rng)
        elapsed = time.perf_counter() - t0
        if step % 100 == 0 or step == steps - 1:
            log(f"step {step}/{steps} loss {running:.4f} ({elapsed:.0f} s)")
        if time_limit_s is not None and elapsed > time_limit_s:
            log(f"time limit reached at step {step}")
            break
    model.eval()
    return model


def predict_torch(model: Any, x: NDArray[np.float32]) -> NDArray[np.float32]:
    """The model's probabilities (H, W) for one normalised input (H, W) (padded to a multiple
    of 8 and cropped back)."""
    torch = require_torch()
    H, W = x.shape
    Hp, Wp = -(-H // 8) * 8, -(-W // 8) * 8
    xp = np.pad(x, ((0, Hp - H), (0, Wp - W)), mode="reflect")
    with torch.no_grad():
        p = model(torch.from_numpy(xp[None, None].astype(np.float32)))
    return np.asarray(p[0, 0, :H, :W].numpy(), dtype=np.float32)


def export_onnx(model: Any, path: Path, threshold: float, meta: dict[str, str]) -> Path:
    """Write ``model`` as ONNX (input ``image`` (1, 1, H, W), H and W multiples of 8, output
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
