"""Viewpoint planner benchmark (issue 3): time per ROI, per batch of 4, optimality gap
against a dense brute force, and the same for a straightforward per-pose loop of the paper's
method, all measured in this run. The last line of output is JSON.

    .venv/bin/python benchmarks/viewpoint.py [--rois 100] [--loop-rois 4] [--seed 2024]

Runs on one core (BLAS/OpenMP threads pinned to 1 before numpy loads).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from culvert_vision.config import load_rig  # noqa: E402
from culvert_vision.geometry import CulvertCircle  # noqa: E402
from culvert_vision.planning import PlannerConfig, plan_viewpoints  # noqa: E402
from culvert_vision.planning.optimizer import Grid  # noqa: E402
from culvert_vision.planning.reference import (  # noqa: E402
    brute_force,
    loop_grid_search,
    random_wall_rois,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rois", type=int, default=100, help="random ROIs for timing and gap")
    ap.add_argument("--loop-rois", type=int, default=4, help="ROIs for the per-pose loop")
    ap.add_argument(
        "--loop-max-poses",
        type=int,
        default=None,
        help="subsample the loop's grid to this many poses and extrapolate",
    )
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args()

    rig = load_rig()
    circle = CulvertCircle(0.6, 0.0, -0.1)  # the paper's 1.2 m culvert, gimbal 0.1 m above
    cfg = PlannerConfig()
    rois = random_wall_rois(circle, args.rois, seed=args.seed)
    plan_viewpoints(rois[:2], circle, 0.0, rig, cfg)  # warm-up (imports, caches)

    # Wall time and this process's CPU time: on a shared machine the CPU time is the better
    # estimate of what one free core takes.
    single, single_cpu, results = [], [], []
    for roi in rois:
        t, c = time.perf_counter(), time.process_time()
        res = plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0]
        single.append(time.perf_counter() - t)
        single_cpu.append(time.process_time() - c)
        results.append(res)
    batches, batches_cpu = [], []
    for i in range(0, len(rois) - 3, 4):
        t, c = time.perf_counter(), time.process_time()
        plan_viewpoints(rois[i : i + 4], circle, 0.0, rig, cfg)
        batches.append(time.perf_counter() - t)
        batches_cpu.append(time.process_time() - c)

    gaps, bf_times = [], []
    for roi, res in zip(rois, results, strict=True):
        if not res.feasible:
            continue
        t = time.perf_counter()
        ref = brute_force(roi, circle, 0.0, rig, cfg, refine=4, upper_bound=res.cost)
        bf_times.append(time.perf_counter() - t)
        gaps.append((res.cost - ref.cost) / ref.cost)
        print(
            f"{roi.id}: planner {res.cost:.6f}  brute force {ref.cost:.6f}  gap {gaps[-1]:+.2e}",
            flush=True,
        )

    loop_single, loop_cpu, loop_gaps, extrapolated = [], [], [], False
    for roi, res in zip(rois[: args.loop_rois], results, strict=False):
        c = time.process_time()
        lt = loop_grid_search(roi, circle, 0.0, rig, cfg, max_poses=args.loop_max_poses)
        scale = lt.grid_poses / max(1, lt.poses_evaluated)
        loop_cpu.append((time.process_time() - c) * scale)
        loop_single.append(lt.grid_seconds_extrapolated + lt.refine_seconds)
        extrapolated = extrapolated or lt.extrapolated
        if not lt.extrapolated and res.feasible:
            ref = brute_force(roi, circle, 0.0, rig, cfg, refine=4, upper_bound=res.cost)
            loop_gaps.append((lt.best_cost - ref.cost) / ref.cost)
        how = f"extrapolated from {lt.poses_evaluated}" if lt.extrapolated else "measured"
        print(f"loop {roi.id}: {loop_single[-1]:.2f} s for {lt.grid_poses} poses ({how})")
    # The per-pose method has nothing to share between ROIs: a batch is its ROIs in turn, so
    # the batch of 4 is the sum over the first four ROIs (scaled when fewer were run).
    loop_batch = sum(loop_single[:4]) * 4 / max(1, len(loop_single[:4]))

    g = Grid.build(rig, cfg)
    gaps_a = np.asarray(gaps)
    out = {
        "benchmark": "viewpoint",
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "threads": 1,
            "load_average_1min": os.getloadavg()[0],
            "cores": os.cpu_count(),
        },
        "grid": {"pan": g.shape[0], "tilt": g.shape[1], "x": g.shape[2], "poses": g.size},
        "rois": len(rois),
        "feasible": int(sum(r.feasible for r in results)),
        "planner": {
            "single_roi_ms_median": 1e3 * float(np.median(single)),
            "batch4_ms_median": 1e3 * float(np.median(batches)),
            "single_roi_cpu_ms_median": 1e3 * float(np.median(single_cpu)),
            "batch4_cpu_ms_median": 1e3 * float(np.median(batches_cpu)),
            "gap_median": float(np.median(gaps_a)),
            "gap_p95": float(np.quantile(gaps_a, 0.95)),
            "gap_max": float(gaps_a.max()),
            "gap_within_0.5pct": int(np.count_nonzero(gaps_a <= 0.005)),
        },
        "loop": {
            "rois": len(loop_single),
            "single_roi_ms_median": 1e3 * float(np.median(loop_single)),
            "single_roi_cpu_ms_median": 1e3 * float(np.median(loop_cpu)),
            "batch4_ms": 1e3 * float(loop_batch),
            "batch4_note": "the per-pose loop plans ROIs one after another: batch of 4 = sum "
            "over the first 4 ROIs" + ("" if len(loop_single) >= 4 else " (scaled from fewer)"),
            "gap_median": float(np.median(loop_gaps)) if loop_gaps else None,
            "extrapolated": extrapolated,
            "extrapolation_note": (
                f"grid time extrapolated from {args.loop_max_poses} random poses of the grid"
                if extrapolated
                else "every grid pose evaluated, measured"
            ),
        },
        "speedup_single": float(np.median(loop_single) / np.median(single)),
        "speedup_single_cpu": float(np.median(loop_cpu) / np.median(single_cpu)),
        "brute_force_s_median": float(np.median(bf_times)),
        "targets": {"single_roi_ms": 50, "batch4_ms": 150, "gap": 0.005},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
