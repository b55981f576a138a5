"""Tiled close-ups end to end on the ``large-defects`` scene: a simulated mission (sim-oracle
proposer, so that the proposals frame the defects whole), its condition coding on the
mosaics of the tiles, and the measured crack length and wet-band area against the truth.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/tiling.py [--run RUN_DIR] [--tile-far]
        [--no-fine-rule]

The mission flies with the shipped planner: its resolution rule (``tiling.fine_mm_per_px`` 1.5,
``tiling.min_fine_share`` 0.5) tiles the two defects, whose single far views see under half of
their patch at 1.5 mm/px. ``--no-fine-rule``: the rule off (each defect one far close-up, the
planner before the rule); ``--tile-far``: ``tiling.tile_far_single_views`` on (every ROI whose
single view is beyond the standoff tiled).

The crack's true length is the simulator's (its centreline, ``crack_length_m``); the band's
true area is the union, on a 5 mm grid of the unrolled wall, of the band's pixels in the
close-ups' truth masks (what the tiles saw of it). The last line is JSON:
{"crack": {"true_m", "measured_m", "error"}, "band": {"true_m2", "measured_m2", "error"},
"tiles": {...}, "wall_s": ...}.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.condition.run import _camera_of, assess_run
from culvert_vision.condition.wallmap import wall_at
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.runfolder import read_run
from culvert_vision.runfolder.images import read_truth

SCENE = "large-defects"


def fly(out: Path, tile_far: bool = False, fine_rule: bool = True) -> Path:
    """The mission on the scene with the shipped planner; ``tile_far``: with
    ``tiling.tile_far_single_views`` on; ``fine_rule=False``: ``tiling.fine_mm_per_px`` off
    (then the 3 m crack and the band are seen from 1.3-1.5 m in one frame each)."""
    import functools

    from culvert_vision.app import launch
    from culvert_vision.planning import load_planner_config, plan_viewpoints

    cfg = load_planner_config()
    tiling: dict[str, Any] = {"tile_far_single_views": tile_far}
    if not fine_rule:
        tiling["fine_mm_per_px"] = None
    cfg = cfg.model_copy(update={"tiling": cfg.tiling.model_copy(update=tiling)})
    opts = launch.LaunchOptions.of(sim=SCENE, vlm="sim-oracle")
    with launch.reserved_run_dir(out, opts) as d:
        mission = launch.build_mission(
            opts, d, plan_fn=functools.partial(plan_viewpoints, config=cfg)
        )
        runner = launch.setup_and_check(mission)
    runner.run()
    return runner.run_dir


def true_area(run: Any, defect_id: str, findings: list[Any], cell_m: float = 0.005) -> float:
    """The union of the defect's truth-mask pixels over every close-up, on a wall grid."""
    t = run.truth["culvert"]
    circle = CulvertCircle(
        float(t["radius_m"]), float(t.get("center_y_m", 0)), float(t.get("center_z_m", 0))
    )
    cells: set[tuple[int, int]] = set()
    for f in findings:
        for c in f.closeups:
            tp = run.path / (c.path[: -len(".png")] + ".truth.npz")
            if not tp.is_file():
                continue
            tr = read_truth(tp)
            ids = list(tr.get("defect_ids") or [])
            if defect_id not in ids:
                continue
            mask = np.asarray(tr["defect_mask"])[::2, ::2] == ids.index(defect_id) + 1
            rr, cc = np.nonzero(mask)
            if rr.size == 0:
                continue
            cam = _camera_of(c, run.rig, (tr["defect_mask"].shape[1], tr["defect_mask"].shape[0]))
            T = run.rig.T_S_C2(
                math.radians(c.pan_deg), math.radians(c.tilt_deg), float(tr.get("x_true_m", c.x_m))
            )
            x, ang, _, _, ok = wall_at(cam, T, circle, np.stack([cc * 2 + 1.0, rr * 2 + 1.0], -1))
            s = ang[ok] * circle.radius_m
            cells |= set(
                zip(
                    np.floor(x[ok] / cell_m).astype(int).tolist(),
                    np.floor(s / cell_m).astype(int).tolist(),
                    strict=True,
                )
            )
    return len(cells) * cell_m * cell_m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", type=Path, help="measure this run folder instead of flying one")
    ap.add_argument(
        "--tile-far",
        action="store_true",
        help="fly with tiling.tile_far_single_views on (every far single view tiled)",
    )
    ap.add_argument(
        "--no-fine-rule",
        action="store_true",
        help="fly with tiling.fine_mm_per_px off (far single views kept whatever they resolve)",
    )
    args = ap.parse_args()
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="tiling-"))
    run_dir = args.run or fly(tmp, tile_far=args.tile_far, fine_rule=not args.no_fine_rule)
    rep = assess_run(run_dir)
    run = read_run(run_dir)
    assert run.truth is not None, f"{run_dir} is no simulator run (no truth.json)"
    truth = {d["id"]: d for d in run.truth["defects"]}
    coded = rep.by_finding()
    by_kind: dict[str, list[Any]] = {}
    for f in run.findings.findings:
        c = coded.get(f.id)
        if c is not None and c.kind:
            by_kind.setdefault(c.kind, []).append((f, c))
    out: dict[str, Any] = {
        "run": str(run_dir),
        "tile_far_single_views": args.tile_far,
        "fine_rule": not args.no_fine_rule,
    }
    cracks = by_kind.get("cracking", [])
    lengths = [
        c.measurement.length_mm / 1000
        for _, c in cracks
        if c.measurement and c.measurement.length_mm
    ]
    t_len = float(truth["C1"]["crack_length_m"])
    if lengths:
        m = max(lengths)
        out["crack"] = {
            "true_m": t_len,
            "measured_m": m,
            "error": (m - t_len) / t_len,
            "findings": len(cracks),
        }
    wets = by_kind.get("seepage_wet_staining", [])
    areas = [c.measurement.area_m2 for _, c in wets if c.measurement and c.measurement.area_m2]
    if areas:
        a = max(areas)
        ta = true_area(run, "W1", [f for f, _ in wets])
        out["band"] = {
            "true_m2": ta,
            "measured_m2": a,
            "error": (a - ta) / ta,
            "findings": len(wets),
        }
    out["tiles"] = {
        f.id: {
            "closeups": len(f.closeups),
            "covered_share": getattr(f.viewpoint, "covered_share", None) if f.viewpoint else None,
        }
        for f in run.findings.findings
    }
    out["wall_s"] = time.perf_counter() - t0
    for k in ("crack", "band"):
        if k in out:
            print(k, {a: (round(b, 4) if isinstance(b, float) else b) for a, b in out[k].items()})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
