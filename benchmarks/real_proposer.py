"""The offline proposer on whole real photographs, as ``culvert-vision propose IMAGE`` sees
them (no depth, the rig's camera-1 intrinsics scaled to the photo): box recall and precision
against the quay-wall crack boxes, and image-level recall on the real-defect photos.

Sets (``../shared/data``; see their READMEs for sources and licences):

- ``real-cracks/quay-walls/``: Komi, Yoshida and Kameyama, Sensors 25, 4325, 2025 (CC BY-SA
  4.0): 294 drone tiles (256 x 256) of harbour quay walls at three sites (``h1-``, ``k1-``,
  ``o6-``), 432 crack boxes (YOLO ``class cx cy w h``, class 0 = crack);
- ``real-defects/crspee-train7/``: 67 photos of cracked and spalled concrete members (CrSpEE,
  MIT), every one showing at least one crack or spall, no boxes.

Box-match rule (the project's evaluation rule, ``report.evaluation``, in image coordinates): an
ROI matches a labelled crack box when their IoU is at least 0.1 or the ROI's centre lies inside
the labelled box. Box recall: labelled boxes matched by at least one ROI / all labelled boxes;
precision: ROIs matching at least one labelled box / all ROIs. Image-level recall on
real-defects: photos with at least one ROI / all photos (no boxes there, so no precision).

Nothing was tuned on ``o6-`` (the held-out site; it is reported apart) nor on real-defects.
Runtime: the proposer's own time per photo and per megapixel (medians, per set and over all),
wall and CPU seconds; run with OMP_NUM_THREADS=1 for one core's figures.

Run: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/real_proposer.py [--sets ../shared/data]
     [--limit N]
Prints a table and, last, one JSON line. ``measure(sets_root)`` returns the same dict.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

QUAY = Path("real-cracks/quay-walls")
DEFECTS = Path("real-defects")
SITES = ("h1", "k1", "o6")
#: The site no choice of the no-depth cues was made on (reported apart).
HELD_OUT_SITE = "o6"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
MIN_IOU = 0.1


def yolo_boxes(path: Path, cls: int = 0) -> list[tuple[float, float, float, float]]:
    """Boxes (x0, y0, x1, y1) in [0, 1] of class ``cls`` in a YOLO label file."""
    out = []
    for line in path.read_text().split("\n"):
        parts = line.split()
        if len(parts) != 5 or int(float(parts[0])) != cls:
            continue
        cx, cy, w, h = (float(v) for v in parts[1:])
        out.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
    return out


def box_match(rois: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(R, T) bool: ROI r matches labelled box t (IoU >= 0.1 or the ROI's centre inside t).
    Boxes (N, 4) x0, y0, x1, y1 in the same units."""
    if len(rois) == 0 or len(truth) == 0:
        return np.zeros((len(rois), len(truth)), dtype=bool)
    r, t = rois[:, None, :], truth[None, :, :]
    iw = np.clip(np.minimum(r[..., 2], t[..., 2]) - np.maximum(r[..., 0], t[..., 0]), 0, None)
    ih = np.clip(np.minimum(r[..., 3], t[..., 3]) - np.maximum(r[..., 1], t[..., 1]), 0, None)
    inter = iw * ih
    area = lambda b: (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])  # noqa: E731
    iou = inter / np.maximum(area(r) + area(t) - inter, 1e-12)
    cx, cy = (r[..., 0] + r[..., 2]) / 2, (r[..., 1] + r[..., 3]) / 2
    inside = (cx >= t[..., 0]) & (cx <= t[..., 2]) & (cy >= t[..., 1]) & (cy <= t[..., 3])
    return (iou >= MIN_IOU) | inside


def _propose(
    path: Path, proposer: Any
) -> tuple[list[tuple[float, ...]], tuple[float, float], float]:
    """ROI boxes in [0, 1] of one photo as ``propose IMAGE`` gives them, the proposer's
    (wall latency, CPU seconds) and the photo's megapixels. CPU seconds are the process's,
    one core's worth with OMP_NUM_THREADS=1: unlike the wall time, they hold on a loaded
    machine."""
    from culvert_vision.cli.vlm import camera1_frame

    frame = camera1_frame(path, None, None)
    c0 = time.process_time()
    res = proposer.propose(frame)
    cpu = time.process_time() - c0
    if res.failure is not None:
        raise RuntimeError(f"{path.name}: {res.failure}")
    H, W = frame.rgb.shape[:2]
    return [tuple(r.box) for r in res.rois], (float(res.latency_s), cpu), W * H / 1e6


def _images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)


def quay_walls(
    root: Path, proposer: Any, limit: int | None = None, sites: list[str] | None = None
) -> dict[str, Any]:
    """Box recall and precision per site and over all sites (``sites``: those only)."""
    per: dict[str, dict[str, int]] = {
        s: {"images": 0, "boxes": 0, "found": 0, "rois": 0, "hits": 0, "with_roi": 0} for s in SITES
    }
    lat: list[tuple[float, float]] = []
    mpx: list[float] = []
    images = _images(root / "images")
    if sites is not None:
        images = [p for p in images if p.name.split("-", 1)[0] in sites]
    for img in images[:limit]:
        site = img.name.split("-", 1)[0]
        truth = np.asarray(yolo_boxes(root / "labels" / f"{img.stem}.txt")).reshape(-1, 4)
        rois, dt, mp = _propose(img, proposer)
        lat.append(dt)
        mpx.append(mp)
        m = box_match(np.asarray(rois).reshape(-1, 4), truth)
        c = per.setdefault(site, dict.fromkeys(per[SITES[0]], 0))
        c["images"] += 1
        c["boxes"] += len(truth)
        c["found"] += int(m.any(axis=0).sum())
        c["rois"] += len(rois)
        c["hits"] += int(m.any(axis=1).sum())
        c["with_roi"] += int(len(rois) > 0)
    rows = {s: _rates(c) for s, c in per.items()}
    tuned = [s for s in per if s != HELD_OUT_SITE]
    rows["tuned sites (" + "+".join(tuned) + ")"] = _rates(_sum(per[s] for s in tuned))
    rows["all"] = _rates(_sum(per.values()))
    return {"rows": rows, "latency_s": lat, "mpx": mpx}


def _sum(counts: Any) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[k] = out.get(k, 0) + v
    return out


def _rates(c: dict[str, int]) -> dict[str, Any]:
    return {
        **c,
        "box_recall": c["found"] / c["boxes"] if c["boxes"] else None,
        "precision": c["hits"] / c["rois"] if c["rois"] else None,
        "image_recall": c["with_roi"] / c["images"] if c["images"] else None,
    }


def real_defects(root: Path, proposer: Any, limit: int | None = None) -> dict[str, Any]:
    """Photos with at least one ROI, of every photo under ``root``."""
    n = with_roi = rois = 0
    lat: list[tuple[float, float]] = []
    mpx: list[float] = []
    missed: list[str] = []
    for img in _images(root)[:limit]:
        boxes, dt, mp = _propose(img, proposer)
        n += 1
        rois += len(boxes)
        with_roi += int(bool(boxes))
        if not boxes:
            missed.append(img.name)
        lat.append(dt)
        mpx.append(mp)
    return {
        "images": n,
        "with_roi": with_roi,
        "image_recall": with_roi / n if n else None,
        "rois_per_image": rois / n if n else None,
        "no_roi": missed,
        "latency_s": lat,
        "mpx": mpx,
    }


def measure(
    sets_root: Path,
    limit: int | None = None,
    options: dict[str, Any] | None = None,
    sites: list[str] | None = None,
) -> dict[str, Any]:
    """The figures above for the sets under ``sets_root`` (the folder holding
    ``real-cracks/`` and ``real-defects/``); a set that is not there is left out.
    ``options``: OfflineConfig fields (default: the shipped settings)."""
    from culvert_vision.perception.offline import OfflineProposer

    proposer = OfflineProposer(**(options or {}))
    out: dict[str, Any] = {
        "rule": f"IoU >= {MIN_IOU} or the ROI's centre inside the labelled box",
        "held_out_site": HELD_OUT_SITE,
        "config": {
            k: v
            for k, v in proposer.config.model_dump().items()
            if k in ("work_width", "max_rois", "min_score", "appearance_cues", "photo_line_px")
            or (options and k in options)
        },
    }
    lat: list[tuple[float, float]] = []
    mpx: list[float] = []
    by_set: dict[str, dict[str, float]] = {}
    if (sets_root / QUAY / "images").is_dir():
        q = quay_walls(sets_root / QUAY, proposer, limit, sites)
        by_set["quay_walls"] = _runtime(q["latency_s"], q["mpx"])
        lat += q.pop("latency_s")
        mpx += q.pop("mpx")
        out["quay_walls"] = q["rows"]
    if (sets_root / DEFECTS).is_dir():
        d = real_defects(sets_root / DEFECTS, proposer, limit)
        by_set["real_defects"] = _runtime(d["latency_s"], d["mpx"])
        lat += d.pop("latency_s")
        mpx += d.pop("mpx")
        out["real_defects"] = d
    if lat:
        out["runtime"] = {
            **_runtime(lat, mpx),
            "by_set": by_set,
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
            "load_avg_1min": os.getloadavg()[0],
        }
    return out


def _runtime(lat: list[tuple[float, float]], mpx: list[float]) -> dict[str, float]:
    """Medians of the proposer's time per photo and per megapixel: wall seconds and CPU
    seconds (one core's worth with OMP_NUM_THREADS=1). A photo is analysed at ``work_width``
    (320 px wide), so the time per photo hardly grows with its size."""
    w, c, m = (
        np.asarray(v, dtype=np.float64) for v in ([t[0] for t in lat], [t[1] for t in lat], mpx)
    )
    m = np.maximum(m, 1e-9)
    return {
        "photos": len(lat),
        "median_s_per_photo": float(np.median(w)),
        "median_cpu_s_per_photo": float(np.median(c)),
        "median_s_per_mpx": float(np.median(w / m)),
        "median_cpu_s_per_mpx": float(np.median(c / m)),
        "median_mpx": float(np.median(m)),
    }


def _table(res: dict[str, Any]) -> None:
    def f(v: Any) -> str:
        return "-" if v is None else f"{v:.2f}"

    print(f"offline proposer on whole photos (no depth); match: {res['rule']}")
    print(f"{'set':34s} {'images':>6s} {'boxes':>6s} {'recall':>12s} {'precision':>14s} img>=1")
    for name, r in res.get("quay_walls", {}).items():
        label = f"quay-walls {name}" + (" (held out)" if name == res["held_out_site"] else "")
        print(
            f"{label:34s} {r['images']:6d} {r['boxes']:6d} "
            f"{f(r['box_recall']):>5s} ({r['found']:3d}) {f(r['precision']):>6s} "
            f"({r['hits']:3d}/{r['rois']:3d}) {f(r['image_recall'])}"
        )
    d = res.get("real_defects")
    if d:
        print(
            f"{'real-defects (image level)':34s} {d['images']:6d} {'':>6s} {'':>12s} "
            f"{'':>14s} {f(d['image_recall'])} ({d['with_roi']}/{d['images']}), "
            f"{d['rois_per_image']:.1f} ROIs a photo"
        )
    rt = res.get("runtime")
    if rt:
        for name, r in [*rt.get("by_set", {}).items(), ("all", rt)]:
            print(
                f"runtime {name:12s}: {r['median_cpu_s_per_photo'] * 1000:.0f} ms CPU a photo "
                f"({r['median_mpx']:.2f} Mpx), {r['median_cpu_s_per_mpx']:.2f} CPU s/Mpx; wall "
                f"{r['median_s_per_photo'] * 1000:.0f} ms, {r['median_s_per_mpx']:.2f} s/Mpx "
                f"(medians of {r['photos']})"
            )
        print(
            f"  OMP_NUM_THREADS={rt['omp_num_threads']}, load {rt['load_avg_1min']:.1f}"
            " (wall times are load-bound on a shared machine; CPU time is one core's)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--sets",
        type=Path,
        default=Path(__file__).resolve().parents[1].parent / "shared/data",
        help="the folder of real-cracks/ and real-defects/ (default: ../shared/data)",
    )
    ap.add_argument("--limit", type=int, default=None, help="at most this many photos a set")
    ap.add_argument("--options", type=json.loads, default={}, help="OfflineConfig fields, JSON")
    ap.add_argument("--sites", nargs="*", default=None, help="quay-wall sites only (tuning)")
    args = ap.parse_args()
    if not args.sets.is_dir():
        sys.exit(f"no data sets at {args.sets} (give --sets DIR)")
    t0 = time.perf_counter()
    res = measure(args.sets, args.limit, args.options, args.sites)
    res["wall_s"] = time.perf_counter() - t0
    _table(res)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
