"""Field time of the full 66 m culvert-110 mission, portal to portal, against its floor, with
the quality of its findings beside it, for every schedule and at several VLM latencies.

The paper (IV-C): < 60 s per VLM call, 3-4 ROIs per waypoint, ~15 s per ROI visit, three
waypoints in ~7 min, extrapolated to < 90 min for the 66 m culvert.

Each configuration runs the real loop on the simulator: renderer, sim-oracle proposer and
assessor (with false alarms so that a waypoint has about 3-4 ROIs, and the modelled latency),
depth fusion, culvert fit, the real viewpoint planner. Cameras are rendered at reduced
resolution (``--scale``): simulated time does not depend on it (the planner's costs are
fractions of the image). Times are simulated seconds on the mission clock.

    python benchmarks/mission_time.py [--latency 15 55 120] [--configs far,entrance,...]

``field_time_s``: from the start at the entrance until the robot is out at its exit portal
(``far``: x = 66 m; ``entrance``: back at x = 0). ``floor_s``: the same mission's shortest walk
through every frame and close-up to that portal at 0.3 m/s plus a 5 s settle per close-up stop
(:mod:`culvert_vision.mission.fieldtime`); ``ratio`` = field / floor. ``mission_time_s``: when
findings.json is written (assessments may finish after the robot is out). Quality against the
truth: recall, precision, the close-ups' ground sampling distance (median mm/px at the
benchmark's camera scale) and the share of matched findings whose close-ups show the defect;
``assessed_defects``: the true defects whose finding got a label, and ``unassessed_vs`` those
the reference configuration (``--reference``, default ``today``) assesses and this one not.

Configurations (``CONFIGS``): ``paper`` (wait for each answer), ``today`` (the default before
issue 26: ``auto`` next frame, stopping for frames, assessments free to fill every VLM slot),
``far`` (the default for a far exit: ``auto``, frames on the move, a slot kept for proposals),
``far-sweep3``, ``far-lookahead`` (each frame 4.9 m before its waypoint), ``entrance``
(survey out, inspect back, need-ordered: the default for an entrance exit),
``today-entrance`` (derived from ``today``'s run: its last robot work, then the walk back to
the entrance), ``entrance-fifo`` (proposals and plans in waypoint order: the entrance default
before the need-ordered schedule), ``*-stop`` (frames taken standing), ``entrance-8`` (8 calls
in flight) and ``*-429`` (30 % of calls refused as rate limited; the mission backs off and
asks again).

Prints a table and, as its last line, the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from culvert_vision.app import launch
from culvert_vision.report.evaluation import evaluate_run
from culvert_vision.runfolder import read_journal

_TODAY: dict[str, Any] = {"frames_on_the_move": False, "vlm_reserved_for_proposals": 0}
CONFIGS: dict[str, dict[str, Any]] = {
    "paper": {"pipeline": False, "merge_stops": False, "exit": "far", **_TODAY},
    "today": {"next_frame": "auto", "exit": "far", **_TODAY},
    "far": {"next_frame": "auto", "exit": "far"},
    "far-sweep3": {"next_frame": "sweep", "sweep_waypoints": 3, "exit": "far"},
    "far-sweep3-r3": {
        "next_frame": "sweep",
        "sweep_waypoints": 3,
        "exit": "far",
        "vlm_reserved_for_proposals": 3,
    },
    "far-r2": {"next_frame": "auto", "exit": "far", "vlm_reserved_for_proposals": 2},
    "far-stop": {"next_frame": "auto", "exit": "far", "frames_on_the_move": False},
    # look-ahead: waypoint k's frame taken 4.9 m early, at x_{k-1} + 0.1 m (issue 26's far-exit
    # question: do frames from further back keep recall and close-up resolution?)
    "far-lookahead": {"next_frame": "on-the-way", "lookahead_m": 4.9, "exit": "far"},
    "far-429": {"next_frame": "auto", "exit": "far", "oracle_rate_limit_rate": 0.3},
    "entrance": {"exit": "entrance"},
    "entrance-stop": {"exit": "entrance", "frames_on_the_move": False},
    "entrance-fifo": {"exit": "entrance", "need_ordered": False},
    "entrance-429": {"exit": "entrance", "oracle_rate_limit_rate": 0.3},
    "entrance-8": {"exit": "entrance", "vlm_max_in_flight": 8},
}
DEFAULT_CONFIGS = "paper,today,far,far-sweep3,entrance,far-429,entrance-429"


def _options(name: str, latency_s: float, scale: float, fa: float, seed: int) -> Any:
    over = {k: v for k, v in CONFIGS[name].items() if not k.startswith("_")}
    return launch.LaunchOptions.of(
        sim="culvert-110",
        vlm="sim-oracle",
        oracle_latency_s=latency_s,
        oracle_false_alarm_rate=fa,
        camera_scale=scale,
        seed=seed,
        **over,
    )


def _quality(run_dir: Path) -> dict[str, Any]:
    ev = evaluate_run(run_dir)
    cq = ev.get("closeup_quality", {})
    doc = json.loads((run_dir / "findings.json").read_text())
    labelled = {f["id"] for f in doc["findings"] if f.get("label")}
    assessed = sorted({m["defect"] for m in ev["matches"] if m["finding"] in labelled})
    return {
        "recall": ev["recall"],
        "precision": round(float(ev["precision"] or 0.0), 3),
        "missed": ev["missed_defects"],
        "gsd_mm_px": round(float(cq.get("gsd_mm_px", {}).get("median") or 0.0), 3),
        "defect_shown": cq.get("truth", {}).get("defect_shown"),
        "assessed_defects": assessed,
    }


def run_one(
    name: str, latency_s: float, scale: float, false_alarms: float, seed: int, out: Path
) -> dict[str, Any]:
    opts = _options(name, latency_s, scale, false_alarms, seed)
    runner = launch.start(opts, out, run_dir=out / f"{name}-{latency_s:g}")
    t0 = time.perf_counter()
    runner.run()
    wall = time.perf_counter() - t0
    doc = json.loads((runner.run_dir / "findings.json").read_text())
    j = read_journal(runner.run_dir / "journal.jsonl")
    props = [e["event"]["proposal"] for e in j.of_type("proposal")]
    n_rois = [len(p["rois"]) for p in props if p["role"] == "primary"]
    s = doc["summary"]
    field, floor = float(s["field_time_s"]), float(s["floor_s"])
    return {
        "config": name,
        "latency_s": latency_s,
        "exit": s.get("exit"),
        "field_time_s": round(field, 1),
        "floor_s": round(floor, 1),
        "ratio": round(field / floor, 3),
        "floor_walk_m": s.get("floor_walk_m"),
        "mission_time_s": round(float(s["sim_time_s"]), 1),
        "waypoints": s["waypoints"],
        "rois_per_waypoint": round(statistics.mean(n_rois), 2) if n_rois else 0.0,
        "findings": s["findings"],
        "closeups": s["closeups"],
        "assessed": s["assessed"],
        "vlm_calls": len(j.of_type("vlm_request")),
        "vlm_backoffs": len(j.of_type("vlm_backoff")),
        **_quality(runner.run_dir),
        "wall_s": round(wall, 1),
        "run_dir": str(runner.run_dir),
    }


def today_walked_back(
    r: dict[str, Any], run_dir: Path, speed_m_s: float, settle_s: float
) -> dict[str, Any]:
    """``today``'s run with its exit at the entrance: the same schedule until its last close-up
    or frame, then the walk back (what a crew did before survey-out-inspect-back)."""
    from culvert_vision.mission.fieldtime import route_m

    j = read_journal(run_dir / "journal.jsonl")
    robot = [e for e in j.entries if e.get("type") in ("observation", "capture")]
    last = robot[-1]
    rec = last["event"]["frame" if last["type"] == "observation" else "capture"]
    gait_s = 1.0  # the simulated base's start and stop (SimOptions.gait_overhead_s)
    field = float(last["t_sim_s"]) + float(rec["x_m"]) / speed_m_s + gait_s
    xs = [
        float(e["event"]["frame" if e["type"] == "observation" else "capture"]["x_m"])
        for e in robot
    ]
    walk = route_m(0.0, xs, 0.0)
    floor = walk / speed_m_s + r["closeups"] * settle_s
    out = {**r, "config": "today-entrance", "exit": "entrance"}
    out.update(
        field_time_s=round(field, 1),
        floor_s=round(floor, 1),
        ratio=round(field / floor, 3),
        floor_walk_m=round(walk, 3),
    )
    return out


def _row(r: dict[str, Any]) -> str:
    miss = ",".join(r["unassessed_vs"]) or "-"
    return (
        f"{r['config']:15s} {r['latency_s']:5.0f} s  field {r['field_time_s'] / 60:5.1f} min  "
        f"floor {r['floor_s'] / 60:4.1f} min  x{r['ratio']:.2f}  "
        f"mission {r['mission_time_s'] / 60:5.1f} min  close-ups {r['closeups']:3d}  "
        f"recall {r['recall']:.2f}  prec {r['precision']:.2f}  gsd {r['gsd_mm_px']:.3f}  "
        f"shown {r['defect_shown'] if r['defect_shown'] is None else round(r['defect_shown'], 2)}"
        f"  assessed {len(r['assessed_defects']):2d} (lost {miss})  429s {r['vlm_backoffs']}  "
        f"(wall {r['wall_s']:.0f} s)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--latency", type=float, nargs="+", default=[15.0, 55.0, 120.0], help="s per VLM call"
    )
    ap.add_argument("--scale", type=float, default=0.25, help="camera resolution scale")
    ap.add_argument("--false-alarms", type=float, default=2.5, help="oracle false alarms per frame")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--configs", default=DEFAULT_CONFIGS)
    ap.add_argument("--reference", default="today", help="quality reference configuration")
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here")
    args = ap.parse_args()
    names = [c.strip() for c in args.configs.split(",") if c.strip()]
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown config(s) {unknown}; choose from {', '.join(CONFIGS)}")
    if args.reference not in names:
        names.insert(0, args.reference)
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        for lat in args.latency:
            ref: dict[str, Any] | None = None
            for n in [args.reference, *(m for m in names if m != args.reference)]:
                rows = [run_one(n, lat, args.scale, args.false_alarms, args.seed, out)]
                if n == "today":
                    rows.append(today_walked_back(rows[0], Path(rows[0]["run_dir"]), 0.3, 5.0))
                for r in rows:
                    ref = ref or r
                    lost = set(ref["assessed_defects"]) - set(r["assessed_defects"])
                    r["unassessed_vs"] = sorted(lost)
                    results.append(r)
                    print(_row(r), file=sys.stderr, flush=True)
    print(
        json.dumps(
            {
                "benchmark": "mission_time",
                "scene": "culvert-110",
                "scale": args.scale,
                "reference": args.reference,
                "results": results,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
