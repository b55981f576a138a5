"""What the project finds and measures on real photographs with hand-drawn labels
(``/work/shared/data/real-cracks/``, see its README for the sets and their licences), nothing
of them trained on.

Part ``crack``: the close-up crack segmenters (the ridge filter and the learned model) on
DeepCrack's test and train splits and CrackForest: centreline precision, recall and F at a
2-pixel tolerance (counts summed over the set at the model's fixed threshold, chosen on a
held-out part of DeepCrack's train split, never on its test split), image-level detection,
false crack length on crack-free 128-px crops of the same photos, crack width in px against
the mask's (share of cracks within 30 % of the mask's median width: the mask's width across
the crack, the headline, and beside it twice the distance transform on the centreline and
that minus one, ``crackscore.WIDTH_REFERENCES``), box recall of the
crack finder on the quay-wall tiles, seconds per megapixel on one core, and the time of one
full 2448 x 2048 close-up. Part ``proposer``: the offline proposer on whole photos, measured by
``benchmarks/real_proposer.py`` when that module is present.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/real_images.py [--part crack|proposer|all]
        [--sets deepcrack-test,crackforest,...] [--crack-model FILE] [--limit N]

The last line is JSON: {"crack": {"<set>": {"ridge": {...}, "model": {...}}, "closeup_s":
{...}}, "proposer": {...}}.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.condition.crackmodel import RidgeSegmenter, crack_segmenter
from culvert_vision.condition.crackscore import evaluate_images, labelled_pairs, read_image
from culvert_vision.condition.segment import linear_luminance

DATA = Path("/work/shared/data/real-cracks")
#: set name -> (images, masks or None, YOLO boxes or None)
SETS: dict[str, tuple[Path, Path | None, Path | None]] = {
    "deepcrack-test": (DATA / "deepcrack/test/images", DATA / "deepcrack/test/masks", None),
    "deepcrack-train": (DATA / "deepcrack/train/images", DATA / "deepcrack/train/masks", None),
    "crackforest": (DATA / "crackforest/images", DATA / "crackforest/masks", None),
    "quay-walls": (DATA / "quay-walls/images", None, DATA / "quay-walls/labels"),
}
#: Published centreline / region F on the same sets, beside ours (not the same protocol
#: in every detail: see the README's table).
ANCHORS = {"deepcrack-test": 0.86, "crackforest": 0.86}


def _set_files(name: str, limit: int | None) -> tuple[list[Path], list[Path | None], Any]:
    images, masks, boxes = SETS[name]
    if masks is not None:
        pairs = labelled_pairs(images, masks)
        ims: list[Path] = [p for p, _ in pairs]
        ms: list[Path | None] = [m for _, m in pairs]
    else:
        ims = sorted(p for p in images.iterdir() if p.suffix.lower() in (".jpg", ".png"))
        ms = [None] * len(ims)
    if limit:
        ims, ms = ims[:limit], ms[:limit]
    bx = None if boxes is None else [boxes / f"{p.stem}.txt" for p in ims]
    return ims, ms, bx


def closeup_seconds(segmenter: Any, repeats: int = 3) -> dict[str, float]:
    """Median seconds of one full 2448 x 2048 close-up (a DeepCrack test photo mirrored out
    to that size), wall clock and this process's CPU time (on a loaded machine the CPU time
    is the figure an idle core would give)."""
    im = read_image(sorted((DATA / "deepcrack/test/images").iterdir())[0])
    reps = (-(-2048 // im.shape[0]), -(-2448 // im.shape[1]), 1)
    big = np.tile(im, reps)[:2048, :2448]
    L = linear_luminance(np.ascontiguousarray(big))
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        segmenter.find(L)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"wall_s": round(statistics.median(wall), 3), "cpu_s": round(statistics.median(cpu), 3)}


def crack_part(sets: list[str], model: str | None, limit: int | None) -> dict[str, Any]:
    segmenters: dict[str, Any] = {"ridge": RidgeSegmenter()}
    learned = crack_segmenter(model)
    if not isinstance(learned, RidgeSegmenter):
        segmenters["model"] = learned
    out: dict[str, Any] = {}
    for name in sets:
        ims, ms, bx = _set_files(name, limit)
        row: dict[str, Any] = {"anchor_f": ANCHORS.get(name)}
        for key, seg in segmenters.items():
            t0 = time.perf_counter()
            row[key] = evaluate_images(seg, ims, ms, bx)
            print(f"{name:16s} {key:6s} {_line(row[key])} ({time.perf_counter() - t0:.0f} s)")
            sys.stdout.flush()
        out[name] = row
    out["closeup_s"] = {k: closeup_seconds(s) for k, s in segmenters.items()}
    for k, t in out["closeup_s"].items():
        print(
            f"full 2448 x 2048 close-up, one core, {k}: {t['cpu_s']:.2f} s CPU "
            f"({t['wall_s']:.2f} s wall)"
        )
    return out


def _line(r: dict[str, Any]) -> str:
    if "f" in r:
        fc = r["false_cracks"]
        return (
            f"F {r['f']:.3f} P {r['precision']:.3f} R {r['recall']:.3f} "
            f"det {r['detection']:.2f} width<=30% {r['width_within_30pct']:.2f} "
            f"(med err {r['width_median_rel_error']:.2f}, {r['cracks']} cracks; "
            f"vs 2xEDT {r['width_within_30pct_2edt']:.2f}, "
            f"2xEDT-1 {r['width_within_30pct_2edt_minus_1']:.2f}) "
            f"false {fc['px_per_mpx']:.0f} px/Mpx on {fc['crops']} crops "
            f"({fc['share_with_crack']:.2f} with one) {r['s_per_mpx']:.2f} s/Mpx"
        )
    b = r.get("boxes", {})
    return (
        f"box recall {b.get('box_recall')} crack precision {b.get('crack_precision')} "
        f"{r['s_per_mpx']:.2f} s/Mpx"
    )


def proposer_part() -> dict[str, Any]:
    """The offline proposer on whole photos: ``benchmarks/real_proposer.py`` (its own
    module: box recall on the quay walls, image-level recall on real-defects)."""
    path = Path(__file__).with_name("real_proposer.py")
    if not path.is_file():
        print("proposer part: benchmarks/real_proposer.py is not present")
        return {}
    spec = importlib.util.spec_from_file_location("real_proposer", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    t0 = time.perf_counter()
    result: dict[str, Any] = mod.measure(DATA.parent)
    result["wall_s"] = time.perf_counter() - t0
    mod._table(result)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("crack", "proposer", "all"), default="all")
    ap.add_argument("--sets", default="deepcrack-test,crackforest,deepcrack-train,quay-walls")
    ap.add_argument("--crack-model", default=None, help="ONNX file (default: the shipped one)")
    ap.add_argument("--limit", type=int, default=None, help="first N images of each set")
    a = ap.parse_args()
    out: dict[str, Any] = {}
    if a.part in ("crack", "all"):
        out["crack"] = crack_part(a.sets.split(","), a.crack_model, a.limit)
    if a.part in ("proposer", "all"):
        out["proposer"] = proposer_part()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
