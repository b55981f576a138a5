"""Offline inspection (no VLM): proposal recall and precision, top-ROI precision, assessment
accuracy, confidence calibration and runtime, on ``culvert-110`` and on held-out generated
scenes.

What is scored is what a mission would report. Camera-1 is rendered at the mission's
waypoints (every ``--spacing`` m from the portal, flood light on, sensor and stereo noise as
simulated); the offline proposer runs on each frame with the previous waypoint's frame, as the
mission calls it; every ROI is placed on the wall as the
mission places it (depth fusion, the unrolled patch of the box's outline) and matched to the
scene's defects with the evaluation's rule (``report.evaluation.match_matrix``: IoU >= 0.1,
or the ROI's centre inside the defect). Then:

- recall: defects matched by at least one ROI / all defects of the scene (the evaluation's
  recall; before the mission merges ROIs of one defect seen from two waypoints);
- precision: ROIs that match a defect / all ROIs; top-ROI precision: the same for each frame's
  most probable ROI;
- assessment: camera-2 (a quarter of full resolution, for speed; ``--full-closeups`` for the
  real one) is aimed at each ROI's centre and the offline assessor labels it; accuracy is
  Confirmed/Partially Confirmed on ROIs that match a defect and Not Confirmed on the others
  (the evaluation's rule); "confirmed precision" is the share of Confirmed ROIs that match a
  defect;
- calibration: observed hit rate per band of the proposer's confidence (a reliability table)
  and the expected calibration error (ECE: the ROI-weighted mean gap between the two);
- runtime: the proposer per camera-1 frame (1280 x 720, median) and the assessor per full
  resolution close-up (2448 x 2048, median over ``--timing-closeups`` of them), with the load
  average noted (the machine is shared).

Held-out scenes are generated scenes of seeds the learned stages never saw and no threshold was
chosen on (``offline_common.HELD_OUT_SEEDS``; training uses seeds within 1001-1100, the
proposer's ``min_probability`` was chosen on ``TUNING_SEEDS`` 2007-2022). ``--real`` also
runs the proposer on every photo in ``--real-dir`` and counts failures. Writes nothing.
Prints a table and, last, one JSON line.

Run: .venv/bin/python benchmarks/offline_inspection.py [--scenes culvert-110 generated:2001]
     [--held-out 4] [--spacing 2.5 5] [--frames N] [--no-assess] [--real]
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

sys.path.insert(0, str(Path(__file__).parent))

import offline_common as oc


def run_scene(
    name: str,
    rig0: Any,
    step: float,
    max_frames: int | None,
    assess: bool,
    closeup_scale: int,
    seed: int = 0,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    from culvert_vision.perception.offline import OfflineAssessor, OfflineProposer

    scene = oc.scene_for(name)
    defects, ids = oc.truth_patches(scene)
    robot, rig = oc.make_robot(scene, rig0, seed, closeup_scale)
    proposer, assessor = OfflineProposer(**(options or {})), OfflineAssessor()
    xs = np.arange(0.0, scene.length_m - 1.0 + 1e-9, step)
    if max_frames:
        xs = xs[:max_frames]
    found: set[str] = set()
    rois: list[dict[str, Any]] = []
    top: list[bool] = []
    lat: list[float] = []
    cpu: list[float] = []
    prev = None
    for f in list(oc.frames(robot, xs)):
        c0 = time.process_time()
        # As the mission calls it: with the previous waypoint's frame (its candidates are
        # cached from the previous call, as in a mission).
        res = proposer.propose(f, previous=prev)
        cpu.append(time.process_time() - c0)
        prev = f
        lat.append(res.latency_s)
        best_p, best_hit = -1.0, False
        for r in res.rois:
            patch = oc.place(r.box, f, scene)
            hit = oc.match(patch, defects, ids)
            found |= set(hit)
            row: dict[str, Any] = {
                "x": round(f.x_m, 1),
                "frame": len(lat),
                "hit": hit,
                "confidence": r.confidence,
                "label": None,
            }
            if assess and patch is not None:
                c = oc.closeup(robot, rig, patch, scene)
                if c is not None:
                    a = assessor.assess(r, [c], f)
                    row["label"] = a.label
                    row["assess_s"] = a.latency_s
            rois.append(row)
            if r.follow_up_probability > best_p:
                best_p, best_hit = r.follow_up_probability, bool(hit)
        if res.rois:
            top.append(best_hit)
        print(
            f"  {name} x = {f.x_m:5.1f} m: "
            + (
                ", ".join(
                    f"{'+'.join(q['hit']) or 'FA'}({q['confidence']:.2f}"
                    + (f" {q['label'][:4]}" if q["label"] else "")
                    + ")"
                    for q in rois
                    if q["x"] == round(f.x_m, 1)
                )
                or "-"
            )
            + f"  [{res.latency_s:.2f} s]",
            flush=True,
        )
    return {
        "scene": name,
        "defects": ids,
        "found": sorted(found),
        "rois": rois,
        "top": top,
        "propose_s": lat,
        "propose_cpu_s": cpu,
    }


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    n_def = sum(len(r["defects"]) for r in runs)
    n_found = sum(len(r["found"]) for r in runs)
    rois = [q for r in runs for q in r["rois"]]
    tp = [bool(q["hit"]) for q in rois]
    top = [t for r in runs for t in r["top"]]
    lab = [(q["label"], bool(q["hit"])) for q in rois if q["label"] is not None]
    ok = [
        (lb in ("Confirmed", "Partially Confirmed")) if hit else lb == "Not Confirmed"
        for lb, hit in lab
    ]
    conf = [hit for lb, hit in lab if lb == "Confirmed"]
    return {
        "defects": n_def,
        "recall": n_found / n_def if n_def else None,
        "rois": len(rois),
        "precision": float(np.mean(tp)) if tp else None,
        "precision_top_roi": float(np.mean(top)) if top else None,
        "assessed": len(lab),
        "assessment_accuracy": float(np.mean(ok)) if ok else None,
        "confirmed": len(conf),
        "confirmed_precision": float(np.mean(conf)) if conf else None,
        "missed": [f"{r['scene']}:{d}" for r in runs for d in r["defects"] if d not in r["found"]],
    }


def reliability(runs: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], float | None]:
    """The reliability table of the proposer's confidence and its expected calibration error
    (the ROI-weighted mean |predicted - observed| over the bands)."""
    from culvert_vision.perception.offline.learned import (
        expected_calibration_error,
        reliability_table,
    )

    rois = [q for r in runs for q in r["rois"] if q["confidence"] is not None]
    if not rois:
        return [], None
    p = np.array([q["confidence"] for q in rois])
    y = np.array([bool(q["hit"]) for q in rois])
    return reliability_table(p, y), expected_calibration_error(p, y)


def models() -> dict[str, dict[str, Any]]:
    """What trained the learned stages being measured (the model files' own metadata): no
    retraining on a new generator goes unnoticed in the figures."""
    from culvert_vision.perception.offline.learned import MODEL_FILES, load_model

    out = {}
    for role in MODEL_FILES:
        m = load_model(role)
        out[role] = {
            "file": Path(m.path).name,
            "runtime": "onnxruntime",
            **{k: m.meta.get(k) for k in ("estimator", "library", "trained_on", "n")},
        }
    return out


def operating_point(options: dict[str, Any]) -> dict[str, Any]:
    """The proposer's threshold being measured and where it was chosen (the tuning seeds,
    never the held-out ones, unless ``--options`` overrides it)."""
    from culvert_vision.perception.offline import OfflineConfig

    default = OfflineConfig().min_probability
    value = options.get("min_probability", default)
    seeds = f"generated seeds {oc.TUNING_SEEDS[0]}-{oc.TUNING_SEEDS[-1]}"
    return {
        "min_probability": value,
        "max_rois": options.get("max_rois", OfflineConfig().max_rois),
        "chosen_on": (
            f"the default, chosen on {seeds} by tools/offline_training.py operating-point"
            if value == default
            else "set by --options, not the default"
        ),
    }


def timing(rig0: Any, n: int) -> dict[str, Any]:
    """The assessor on full-resolution close-ups of culvert-110 (median seconds)."""
    from culvert_vision.core.ports import RoiProposal
    from culvert_vision.perception.offline import OfflineAssessor
    from culvert_vision.sim.aim import view_defect

    scene = oc.scene_for("culvert-110")
    robot, rig = oc.make_robot(scene, rig0, 0, closeup_scale=1)
    assessor = OfflineAssessor()
    hyp = RoiProposal(box=(0.4, 0.4, 0.6, 0.6), rationale="timing", follow_up_probability=1.0)
    ts = []
    for d in scene.defects[:n]:
        try:
            pan, tilt, x = view_defect(rig, scene, d)
        except ValueError:
            continue
        robot.base.move_to(x)
        robot.pan_tilt.command(pan, tilt)
        robot.lights.all_off()
        robot.lights.set_inspection(True)
        c = robot.camera2.capture()
        t0 = time.perf_counter()
        assessor.assess(hyp, [c], None)
        ts.append(time.perf_counter() - t0)
    return {
        "closeup_px": [rig.camera2.width, rig.camera2.height],
        "assess_s_median": float(np.median(ts)) if ts else None,
        "n": len(ts),
    }


def real_photos(folder: Path) -> dict[str, Any]:
    from PIL import Image

    from culvert_vision.perception.offline import analyse

    paths = sorted(p for p in folder.rglob("*") if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    errors, n_rois, ts = [], 0, []
    for p in paths:
        try:
            rgb = np.asarray(Image.open(p).convert("RGB"))
            t0 = time.perf_counter()
            an, _ = analyse(rgb)
            ts.append(time.perf_counter() - t0)
            n_rois += len(an)
        except Exception as exc:
            errors.append(f"{p.name}: {type(exc).__name__}: {exc}")
    return {
        "photos": len(paths),
        "errors": errors,
        "rois": n_rois,
        "analyse_s_median": float(np.median(ts)) if ts else None,
    }


def _fmt(v: float | None) -> str:
    return "  -  " if v is None else f"{v:5.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=None, help="default: culvert-110 + held-out")
    ap.add_argument("--held-out", type=int, default=4, help="held-out generated seeds to use")
    ap.add_argument(
        "--spacing",
        "--step",
        dest="spacing",
        type=float,
        nargs="+",
        default=None,
        help="metres between waypoints; several values are measured in one run (default: the "
        "offline mission's 2.5 and the paper's 5)",
    )
    ap.add_argument("--frames", type=int, default=None, help="at most this many per scene")
    ap.add_argument("--no-assess", action="store_true")
    ap.add_argument("--full-closeups", action="store_true", help="assess at full resolution")
    ap.add_argument("--timing-closeups", type=int, default=3)
    ap.add_argument("--real", action="store_true", help="also run on the real photos")
    ap.add_argument("--dump", type=Path, default=None, help="write the per-ROI rows here")
    ap.add_argument("--options", type=json.loads, default={}, help="OfflineConfig fields, JSON")
    ap.add_argument("--real-dir", type=Path, default=Path("/work/shared/data/real-defects"))
    args = ap.parse_args()

    from culvert_vision.app.vlm import OFFLINE_WAYPOINT_SPACING_M, VLM_WAYPOINT_SPACING_M
    from culvert_vision.config.rig import load_rig

    if args.spacing is None:
        args.spacing = [OFFLINE_WAYPOINT_SPACING_M, VLM_WAYPOINT_SPACING_M]

    rig0 = load_rig()
    names = args.scenes or [
        "culvert-110",
        *(f"generated:{s}" for s in oc.HELD_OUT_SEEDS[: args.held_out]),
    ]
    for kind, seeds in (("training", oc.TRAIN_SEEDS), ("tuning", oc.TUNING_SEEDS)):
        seen = {f"generated:{s}" for s in seeds} & set(names)
        if seen:
            print(f"warning: {sorted(seen)} are {kind} scenes", file=sys.stderr)
    out: dict[str, Any] = {
        "benchmark": "offline_inspection",
        "spacing_m": args.spacing,
        "models": models(),
        "operating_point": operating_point(args.options),
    }
    for role, m in out["models"].items():
        print(f"{role} model: {m['file']}, {m['estimator']} ({m['library']}), {m['trained_on']}")
    op = out["operating_point"]
    print(f"proposer operating point: min_probability {op['min_probability']} ({op['chosen_on']})")
    runs: list[dict[str, Any]] = []
    groups: dict[str, list[dict[str, Any]]] = {}
    for step in args.spacing:
        rs = [
            run_scene(
                n,
                rig0,
                step,
                args.frames,
                not args.no_assess,
                1 if args.full_closeups else 4,
                options=args.options,
            )
            for n in names
        ]
        runs += rs
        tag = f" @{step:g} m" if len(args.spacing) > 1 else ""
        groups[f"culvert-110{tag}"] = [r for r in rs if r["scene"] == "culvert-110"]
        groups[f"held-out{tag}"] = [r for r in rs if r["scene"].startswith("generated:")]
    print(
        f"\n{'scenes':20s} {'defects':>7s} {'recall':>6s} {'ROIs':>5s} {'prec':>5s} "
        f"{'top':>5s} {'assess':>6s} {'conf.prec':>9s}"
    )
    for g, rs in groups.items():
        if not rs:
            continue
        s = summarise(rs)
        s["scenes"] = [r["scene"] for r in rs]
        s["reliability"], s["ece"] = reliability(rs)
        out[g] = s
        print(
            f"{g:20s} {s['defects']:7d} {_fmt(s['recall']):>6s} {s['rois']:5d} "
            f"{_fmt(s['precision'])} {_fmt(s['precision_top_roi'])} "
            f"{_fmt(s['assessment_accuracy']):>6s} {_fmt(s['confirmed_precision']):>9s}"
            f"   missed: {', '.join(s['missed']) or '-'}"
        )
    print("\nreliability of the proposer's confidence (observed hit rate per band):")
    for g in groups:
        if out.get(g, {}).get("ece") is not None:
            print(f"  {g:20s} expected calibration error {out[g]['ece']:.3f}")
        for row in out.get(g, {}).get("reliability", []):
            print(
                f"  {g:20s} [{row['lo']:.1f}, {row['hi']:.1f}): n {row['n']:3d}  "
                f"predicted {row['mean_predicted']:.2f}  observed {row['observed']:.2f}"
            )
    lat = [t for r in runs for t in r["propose_s"]]
    out["propose_s_median"] = float(np.median(lat)) if lat else None
    cpu = [t for r in runs for t in r["propose_cpu_s"]]
    out["propose_cpu_s_median"] = float(np.median(cpu)) if cpu else None
    out["timing"] = timing(rig0, args.timing_closeups) if args.timing_closeups else None
    out["load_average"] = [round(v, 2) for v in os.getloadavg()]
    print(
        f"\nruntime: propose {out['propose_s_median']:.3f} s wall, "
        f"{out['propose_cpu_s_median']:.3f} s CPU per camera-1 frame (medians of {len(lat)}); "
        "assess "
        + (
            f"{out['timing']['assess_s_median']:.3f} s per {out['timing']['closeup_px'][0]} x "
            f"{out['timing']['closeup_px'][1]} close-up (median of {out['timing']['n']})"
            if out["timing"] and out["timing"]["assess_s_median"] is not None
            else "not timed"
        )
        + f"; load average {out['load_average']}"
    )
    if args.dump:
        args.dump.write_text(json.dumps(runs))
    if args.real:
        out["real_photos"] = real_photos(args.real_dir)
        rp = out["real_photos"]
        print(
            f"real photos: {rp['photos']} analysed, {len(rp['errors'])} errors, {rp['rois']} "
            f"ROIs, median {rp['analyse_s_median']:.2f} s"
        )
        for e in rp["errors"]:
            print("  " + e)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
