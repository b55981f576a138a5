"""Train the shipped crack segmenter on generated walls only (domain randomisation, see
``culvert_vision.condition.crackgen``), choose its probability threshold on a held-out part of
a labelled set (by default every fifth image of DeepCrack's train split: used for that choice
only, never for the weights), and export it to ONNX.

    PYTHONPATH=src .venv/bin/python tools/train_crack_model.py \
        --out src/culvert_vision/condition/models/crack_unet.onnx [--minutes 25]

Needs the ``[train]`` extra (torch, onnx). Seeded: the same arguments give the same pool of
generated images; the weights then differ only by PyTorch's CPU kernels' order of sums."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from culvert_vision.condition.crack_train import (
    build_model,
    export_onnx,
    labelled_inputs,
    pick_threshold,
    predict_torch,
    require_torch,
    train_model,
)
from culvert_vision.condition.crackgen import generate_sample
from culvert_vision.condition.crackmodel import model_input
from culvert_vision.condition.crackscore import labelled_pairs, read_pair
from culvert_vision.condition.segment import _SRGB_LUT

DEFAULT_HOLDOUT = Path("/work/shared/data/real-cracks/deepcrack/train")


def generated(rng: np.random.Generator, size: int) -> tuple[np.ndarray, np.ndarray]:
    g, m = generate_sample(rng, size)
    return model_input(_SRGB_LUT[g].astype(np.float32)), m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--minutes", type=float, default=25.0)
    ap.add_argument("--steps", type=int, default=40000)
    ap.add_argument("--pool", type=int, default=2000)
    ap.add_argument("--size", type=int, default=160)
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--refresh-every", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=20)
    ap.add_argument("--holdout", type=Path, default=DEFAULT_HOLDOUT)
    a = ap.parse_args()
    torch = require_torch()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    pool = [generated(rng, a.size + 32) for _ in range(a.pool)]
    print(f"generated {len(pool)} walls in {time.perf_counter() - t0:.0f} s", flush=True)
    model = build_model()
    counter = {"n": 0}

    def refresh(r: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        counter["n"] += 1
        if counter["n"] % a.refresh_every:
            return pool[int(r.integers(len(pool)))]
        return generated(r, a.size + 32)

    def checkpoint(m: object, step: int) -> None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        torch.save(m.state_dict(), a.out.with_suffix(".ckpt.pt"))  # type: ignore[attr-defined]
        print(f"checkpoint at step {step}: {a.out.with_suffix('.ckpt.pt')}", flush=True)

    budget = a.minutes * 60 - (time.perf_counter() - t0)
    train_model(
        model, pool, steps=a.steps, batch=a.batch, size=a.size, seed=a.seed,
        refresh=refresh, time_limit_s=budget, log=lambda s: print(s, flush=True),
        checkpoint=checkpoint,
    )  # fmt: skip
    threshold, f = 0.5, float("nan")
    if a.holdout.is_dir():
        pairs = labelled_pairs(a.holdout / "images", a.holdout / "masks")[::5]
        ims, ms = zip(*(read_pair(*p) for p in pairs), strict=True)
        probs = [predict_torch(model, x) for x, _ in labelled_inputs(ims, ms)]
        threshold, f = pick_threshold(probs, ms)
        print(f"threshold {threshold} (F {f:.3f} on {len(pairs)} held-out images)", flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), a.out.with_suffix(".pt"))
    export_onnx(
        model,
        a.out,
        threshold,
        {
            "trained_on": "generated walls only (culvert_vision.condition.crackgen), "
            f"seed {a.seed}; threshold chosen on every fifth image of {a.holdout.name}",
            "licence": "MIT",
        },
    )
    print(f"wrote {a.out} ({a.out.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
