"""Offline proposer on the simulated Culvert 110: recall and precision per defect kind.

Renders camera-1 every ``--step`` metres along the ``culvert-110`` scene with the simulated
robot (flood light on, sensor and depth noise as simulated), runs the offline proposer on
each frame (RGB + depth + pose, as on the robot) and scores its ROIs against the frames'
ground-truth defect masks (``frame.truth``, which the proposer never reads):

- a defect is *visible* in a frame when it covers at least ``--min-px`` pixels;
- an ROI *hits* a visible defect when the box holds >= 30 % of the defect's pixels in that
  frame while defect pixels fill >= 5 % of it (a box over half the frame hits nothing by
  luck), or defect pixels fill >= 20 % of the box;
- view recall: hit (defect, frame) pairs / visible pairs; defect recall: defects hit in at
  least one frame / defects visible in at least one frame (what a mission needs);
- precision: ROIs that hit any defect / all ROIs. The proposer names no defect kinds, so
  precision is class-agnostic; per kind it is the share of ROIs whose best hit is that kind.

With ``--assess`` it also scores the offline assessor: camera-2 (at a quarter of its
resolution, for speed) is aimed at the centre of every defect (``sim.aim.view_defect``) and at
``--decoys`` random wall points (spread along the culvert) whose close-up shows no defect in
its middle half and on under 1 % of the frame; a defect view should come out
Confirmed or Partially Confirmed, a decoy Not Confirmed.

``--generated SEED`` runs on a random scene instead (``sim.generate_scene(SEED, length_m=40,
n_defects=10)``): the check that settings chosen on culvert-110 carry over. ``--calibration``
also prints the share of ROIs that hit a defect per score band (what the confidences are
calibrated against).

Figures, not a threshold. Prints a table and, last, one JSON line.
Run: .venv/bin/python benchmarks/offline_proposer.py [--step 5] [--scene culvert-110]
     [--generated 7] [--assess] [--calibration]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from typing import Any

import numpy as np


def _box_px(box: tuple[float, float, float, float], W: int, H: int) -> tuple[int, int, int, int]:
    return (
        int(np.floor(box[0] * W)),
        int(np.floor(box[1] * H)),
        int(np.ceil(box[2] * W)),
        int(np.ceil(box[3] * H)),
    )


def score_frame(rois: Any, mask: np.ndarray, ids: list[str], min_px: int) -> dict[str, Any]:
    """Hits of one frame's ROIs against its truth mask (int16, 0 = none, i+1 = ids[i])."""
    H, W = mask.shape
    counts = np.bincount(mask.ravel().astype(np.int64), minlength=len(ids) + 1)
    visible = {ids[i - 1]: int(counts[i]) for i in range(1, len(ids) + 1) if counts[i] >= min_px}
    hit: set[str] = set()
    roi_best: list[str | None] = []
    for r in rois:
        u0, v0, u1, v1 = _box_px(r.box, W, H)
        sub = mask[v0:v1, u0:u1]
        area = max(sub.size, 1)
        c = np.bincount(sub.ravel().astype(np.int64), minlength=len(ids) + 1)
        best, best_score = None, 0.0
        for i in range(1, len(ids) + 1):
            did = ids[i - 1]
            if did not in visible or c[i] == 0:
                continue
            cover = c[i] / visible[did]
            fill = c[i] / area
            if (cover >= 0.3 and fill >= 0.05) or fill >= 0.2:
                hit.add(did)
                if max(cover, fill) > best_score:
                    best, best_score = did, max(cover, fill)
        roi_best.append(best)
    return {"visible": visible, "hit": hit, "roi_best": roi_best}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="culvert-110")
    ap.add_argument("--step", type=float, default=5.0, help="metres between frames")
    ap.add_argument("--min-px", type=int, default=200, help="pixels for a defect to be visible")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--assess", action="store_true", help="also score the offline assessor")
    ap.add_argument("--decoys", type=int, default=10)
    ap.add_argument("--generated", type=int, default=None, help="seed of a random scene")
    ap.add_argument("--calibration", action="store_true", help="hit rate per score band")
    args = ap.parse_args()

    from culvert_vision.config.rig import load_rig
    from culvert_vision.perception.offline import OfflineProposer
    from culvert_vision.sim import generate_scene, load_scene, make_sim_robot

    if args.generated is not None:
        scene = generate_scene(args.generated, length_m=40.0, n_defects=10)
        args.scene = f"generated:{args.generated}"
    else:
        scene = load_scene(args.scene)
    rig = load_rig()
    robot = make_sim_robot(scene, rig, seed=args.seed)
    robot.connect()
    robot.lights.set_flood(True)
    proposer = OfflineProposer()
    kind_of = {d.id: d.kind for d in scene.defects}

    xs = np.arange(0.0, scene.length_m + 1e-9, args.step)
    visible_pairs: dict[str, int] = defaultdict(int)
    hit_pairs: dict[str, int] = defaultdict(int)
    seen: set[str] = set()
    found: set[str] = set()
    n_rois = 0
    n_tp = 0
    roi_kind: dict[str, int] = defaultdict(int)
    top_tp = 0
    frames_with_rois = 0
    cue_tp: dict[str, int] = defaultdict(int)
    cue_all: dict[str, int] = defaultdict(int)
    box_areas: list[float] = []
    latencies = []
    render_s = []
    scored: list[tuple[float, bool]] = []  # (score, hit) of every ROI
    prev = None
    for x in xs:
        robot.base.move_to(float(x))
        t0 = time.perf_counter()
        frame = robot.camera1.capture()
        render_s.append(time.perf_counter() - t0)
        res = proposer.propose(frame, previous=prev)  # as the mission calls it
        prev = frame
        latencies.append(res.latency_s)
        assert frame.truth is not None
        s = score_frame(
            res.rois, frame.truth["defect_mask"], list(frame.truth["defect_ids"]), args.min_px
        )
        for did in s["visible"]:
            visible_pairs[kind_of[did]] += 1
            seen.add(did)
        for did in s["hit"]:
            hit_pairs[kind_of[did]] += 1
            found.add(did)
        n_rois += len(res.rois)
        if res.rois:
            frames_with_rois += 1
            top = int(np.argmax([r.follow_up_probability for r in res.rois]))
            top_tp += s["roi_best"][top] is not None
        for r, b in zip(res.rois, s["roi_best"], strict=True):
            cues = r.extra.get("cues", {})
            top = max(cues, key=cues.get) if cues else "?"
            cue_all[top] += 1
            cue_tp[top] += b is not None
            box_areas.append((r.box[2] - r.box[0]) * (r.box[3] - r.box[1]))
            scored.append((float(r.extra.get("score", 0.0)), b is not None))
            if b is not None:
                n_tp += 1
                roi_kind[kind_of[b]] += 1
        print(
            f"x = {x:5.1f} m  rois {len(res.rois)}  visible {sorted(s['visible'])}  "
            f"hit {sorted(s['hit'])}  ({res.latency_s:.2f} s)"
        )

    kinds = sorted({kind_of[d] for d in seen})
    per_kind = {}
    print(
        f"\n{'kind':24s} {'defects':>7s} {'found':>5s} {'views':>5s} {'hit':>4s} "
        f"{'view recall':>11s} {'ROI share':>9s}"
    )
    for k in kinds:
        ds = [d for d in seen if kind_of[d] == k]
        f = [d for d in ds if d in found]
        vr = hit_pairs[k] / visible_pairs[k] if visible_pairs[k] else float("nan")
        share = roi_kind[k] / n_rois if n_rois else 0.0
        per_kind[k] = {
            "defects": len(ds),
            "found": len(f),
            "defect_recall": len(f) / len(ds),
            "views": visible_pairs[k],
            "views_hit": hit_pairs[k],
            "view_recall": vr,
            "roi_share": share,
        }
        print(
            f"{k:24s} {len(ds):7d} {len(f):5d} {visible_pairs[k]:5d} {hit_pairs[k]:4d} "
            f"{vr:11.2f} {share:9.2f}"
        )
    print(
        "\nprecision by the ROI's strongest cue: "
        + ", ".join(
            f"{c} {cue_tp[c]}/{cue_all[c]}" for c in sorted(cue_all, key=lambda c: -cue_all[c])
        )
    )
    total_views = sum(visible_pairs.values())
    summary = {
        "benchmark": "offline_proposer",
        "scene": args.scene,
        "step_m": args.step,
        "frames": len(xs),
        "defects_visible": len(seen),
        "defect_recall": len(found) / len(seen) if seen else None,
        "view_recall": sum(hit_pairs.values()) / total_views if total_views else None,
        "precision": n_tp / n_rois if n_rois else None,
        "precision_top_roi": top_tp / frames_with_rois if frames_with_rois else None,
        "rois": n_rois,
        "rois_per_frame": n_rois / len(xs),
        "box_area_median": float(np.median(box_areas)) if box_areas else None,
        "precision_by_cue": {c: cue_tp[c] / cue_all[c] for c in cue_all},
        "propose_s_median": float(np.median(latencies)),
        "render_s_median": float(np.median(render_s)),
        "per_kind": per_kind,
    }
    print(
        f"\ndefect recall {summary['defect_recall']:.2f}  "
        f"view recall {summary['view_recall']:.2f}  "
        f"precision {summary['precision']:.2f} (top ROI of a frame: "
        f"{summary['precision_top_roi']:.2f})  ({n_rois} ROIs over {len(xs)} frames; "
        f"propose median {summary['propose_s_median']:.3f} s)"
    )
    if scored:
        conf = [
            (lo, hi, [h for s_, h in scored if lo <= s_ < hi])
            for lo, hi in ((0, 5), (5, 10), (10, 30), (30, float("inf")))
        ]
        summary["hit_rate_by_score"] = {
            f"{lo:g}-{hi:g}": (sum(h) / len(h) if h else None, len(h)) for lo, hi, h in conf
        }
        if args.calibration:
            print(
                "hit rate by ROI score: "
                + ", ".join(f"[{lo:g}, {hi:g}) {sum(h)}/{len(h)}" for lo, hi, h in conf)
            )
    if args.assess:
        summary["assessor"] = assess_benchmark(scene, rig, args.decoys, args.seed)
    print(json.dumps(summary))


def assess_benchmark(scene: Any, rig0: Any, n_decoys: int, seed: int) -> dict[str, Any]:
    """Offline assessor on close-ups of every defect and of defect-free decoy views."""
    import dataclasses

    from culvert_vision.geometry import wall_point
    from culvert_vision.perception.offline import OfflineAssessor
    from culvert_vision.seeding import rng_for
    from culvert_vision.sim import make_sim_robot
    from culvert_vision.sim.aim import pan_tilt_towards, view_defect
    from culvert_vision.vlm.types import RoiProposal

    c2 = rig0.camera2
    rig = dataclasses.replace(rig0, camera2=c2.scaled(c2.width // 4, c2.height // 4))
    robot = make_sim_robot(scene, rig, seed=seed)
    robot.connect()
    assessor = OfflineAssessor()

    def shoot(pan: float, tilt: float, x: float) -> tuple[Any, Any]:
        robot.base.move_to(x)
        robot.lights.set_inspection(False)
        robot.lights.set_flood(True)
        f1 = robot.camera1.capture()
        robot.pan_tilt.command(pan, tilt)
        robot.lights.set_flood(False)
        robot.lights.set_inspection(True)
        c = robot.camera2.capture()
        robot.lights.all_off()
        return f1, c

    hyp = RoiProposal(
        box=(0.4, 0.4, 0.6, 0.6), rationale="region to confirm", follow_up_probability=1.0
    )
    rows = []
    print("\noffline assessor")
    for d in scene.defects:
        try:
            pan, tilt, x = view_defect(rig, scene, d)
        except ValueError:
            continue
        f1, c = shoot(pan, tilt, x)
        res = assessor.assess(hyp, [c], f1)
        rows.append({"truth": d.kind, "label": res.label})
        print(f"  {d.id} {d.kind:24s} -> {res.label}  ({res.description})")
    rng = rng_for(seed, "assessor-decoys")
    # Decoys spread along the whole culvert (every section), at random places on the wall.
    for k in range(n_decoys):
        for _ in range(30):
            x = float((k + rng.uniform(0.1, 0.9)) * (scene.length_m - 3.0) / max(n_decoys, 1) + 2.0)
            p = wall_point(x, float(rng.uniform(-2.0, 2.0)) % (2 * np.pi), scene.circle_S)
            pan, tilt = pan_tilt_towards(rig, p, x - 1.5)
            (p0, p1), (t0, t1) = rig.pan_limits_rad, rig.tilt_limits_rad
            if not (p0 < pan < p1 and t0 < tilt < t1):
                continue
            f1, c = shoot(pan, tilt, x - 1.5)
            if c.truth is not None:
                # A decoy: nothing in the centre that is assessed, next to nothing elsewhere
                # (a grazing view down the culvert always catches a far defect or two).
                m = c.truth["defect_mask"] > 0
                H, W = m.shape
                if (
                    m[int(0.25 * H) : int(0.75 * H), int(0.25 * W) : int(0.75 * W)].any()
                    or m.mean() > 0.01
                ):
                    continue
            res = assessor.assess(hyp, [c], f1)
            rows.append({"truth": None, "label": res.label})
            print(f"  decoy x = {x:5.1f} m {'':15s} -> {res.label}  ({res.description})")
            break
    pos = [r for r in rows if r["truth"] is not None]
    neg = [r for r in rows if r["truth"] is None]
    out = {
        "defect_views": len(pos),
        "confirmed": sum(r["label"] == "Confirmed" for r in pos),
        "partially_confirmed": sum(r["label"] == "Partially Confirmed" for r in pos),
        "decoys": len(neg),
        "decoys_not_confirmed": sum(r["label"] == "Not Confirmed" for r in neg),
    }
    print(
        f"  defects confirmed {out['confirmed']} + partially {out['partially_confirmed']} "
        f"of {out['defect_views']}; decoys not confirmed {out['decoys_not_confirmed']} "
        f"of {out['decoys']}"
    )
    return out


if __name__ == "__main__":
    main()
