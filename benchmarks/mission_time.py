"""Simulated field time of the full 66 m culvert-110 mission, with and without pipelining.

The paper (IV-C): < 60 s per VLM call, 3-4 ROIs per waypoint, ~15 s per ROI visit, three
waypoints in ~7 min, extrapolated to < 90 min for the 66 m culvert. The floor is ~8 min
(220 s of walking at 0.3 m/s plus a 5 s settle per close-up).

Each configuration runs the real loop on the simulator: renderer, sim-oracle proposer and
assessor (with false alarms so that a waypoint has about 3-4 ROIs, and the paper's latency),
depth fusion, culvert fit, the real viewpoint planner. Cameras are rendered at reduced
resolution (``--scale``): simulated time does not depend on it (the planner's costs are
fractions of the image). Times are simulated seconds on the mission clock.

    python benchmarks/mission_time.py [--latency 55] [--scale 0.25] [--configs paper,...]

``field_time_s`` is when the robot's last capture is done (it can walk out);
``mission_time_s`` is when findings.json is written (the paper's loop assesses every ROI
after the last waypoint, one call at a time; pipelined, assessments run during the mission).
Configurations: ``paper`` (wait for each answer, one close-up per ROI), ``paper+merge``
(the planner's merged stops), ``on-the-way[+Lm]`` (next frame taken in passing, L m early),
``peek`` (walk ahead for the next frame, back for the stops), ``auto`` (peek when answers are
slow: the default), ``sweep3`` (frames of 3 waypoints, then one pass).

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

from culvert_vision.app import launch
from culvert_vision.runfolder import read_journal

CONFIGS: dict[str, dict[str, object]] = {
    # the paper's loop: wait for each answer, one close-up per ROI, assess at the end
    "paper": {"pipeline": False, "merge_stops": False},
    "paper+merge": {"pipeline": False, "merge_stops": True},
    # pipelined, the next frame taken in passing at x_{k+1} - lookahead among k's stops
    "on-the-way": {
        "pipeline": True,
        "merge_stops": True,
        "next_frame": "on-the-way",
        "lookahead_m": 0.0,
    },
    "on-the-way+2m": {
        "pipeline": True,
        "merge_stops": True,
        "next_frame": "on-the-way",
        "lookahead_m": 2.0,
    },
    "on-the-way+4m": {
        "pipeline": True,
        "merge_stops": True,
        "next_frame": "on-the-way",
        "lookahead_m": 4.0,
    },
    # pipelined, walk ahead to x_{k+1} for its frame, back for k's stops (the default)
    "peek": {"pipeline": True, "merge_stops": True, "next_frame": "peek"},
    # pipelined, frames of 2 (3) waypoints, then one ascending pass over their stops
    "sweep2": {"pipeline": True, "merge_stops": True, "next_frame": "sweep", "sweep_waypoints": 2},
    "sweep3": {"pipeline": True, "merge_stops": True, "next_frame": "sweep", "sweep_waypoints": 3},
    "auto": {"pipeline": True, "merge_stops": True, "next_frame": "auto"},
    "peek-nomerge": {"pipeline": True, "merge_stops": False, "next_frame": "peek"},
}


def run_one(
    name: str, latency_s: float, scale: float, false_alarms: float, seed: int, out: Path
) -> dict[str, object]:
    over = CONFIGS[name]
    opts = launch.LaunchOptions(
        sim="culvert-110",
        vlm="sim-oracle",
        oracle_latency_s=latency_s,
        oracle_false_alarm_rate=false_alarms,
        camera_scale=scale,
        seed=seed,
        **over,  # type: ignore[arg-type]
    )
    t0 = time.perf_counter()
    runner = launch.start(opts, out, run_dir=out / name)
    runner.run()
    wall = time.perf_counter() - t0
    doc = json.loads((runner.run_dir / "findings.json").read_text())
    j = read_journal(runner.run_dir / "journal.jsonl")
    caps = j.of_type("capture")
    obs = j.of_type("observation")
    field_s = max(e["t_sim_s"] for e in caps + obs)
    props = [e["event"]["proposal"] for e in j.of_type("proposal")]
    n_rois = [len(p["rois"]) for p in props if p["role"] == "primary"]
    s = doc["summary"]
    return {
        "config": name,
        "pipeline": bool(over["pipeline"]),
        "merge_stops": bool(over["merge_stops"]),
        "next_frame": over.get("next_frame"),
        "sweep_waypoints": over.get("sweep_waypoints"),
        "lookahead_m": float(over.get("lookahead_m", 0.0)),  # type: ignore[arg-type]
        "field_time_s": round(field_s, 1),
        "mission_time_s": round(float(s["sim_time_s"]), 1),
        "waypoints": s["waypoints"],
        "rois_per_waypoint": round(statistics.mean(n_rois), 2) if n_rois else 0.0,
        "findings": s["findings"],
        "closeups": s["closeups"],
        "assessed": s["assessed"],
        "merged": s["merged"],
        "vlm_calls": len(j.of_type("vlm_request")),
        "vlm_busy_s": round(runner.vlm_busy_s, 1),
        "compute_wall_s": round(float(s.get("compute_wall_s", 0.0)), 2),
        "floor_s": round(66.0 / 0.3 + 5.0 * s["closeups"], 1),
        "wall_s": round(wall, 1),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--latency", type=float, default=55.0, help="seconds per VLM call (paper: 45-60)"
    )
    ap.add_argument("--scale", type=float, default=0.25, help="camera resolution scale")
    ap.add_argument("--false-alarms", type=float, default=2.5, help="oracle false alarms per frame")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--configs", default="paper,paper+merge,on-the-way,on-the-way+4m,peek")
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here")
    args = ap.parse_args()
    names = [c.strip() for c in args.configs.split(",") if c.strip()]
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown config(s) {unknown}; choose from {', '.join(CONFIGS)}")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        for n in names:
            r = run_one(n, args.latency, args.scale, args.false_alarms, args.seed, out)
            results.append(r)
            print(
                f"{n:22s} field {r['field_time_s'] / 60:6.1f} min  "
                f"mission {r['mission_time_s'] / 60:6.1f} min  "
                f"ROIs/wp {r['rois_per_waypoint']:.1f}  close-ups {r['closeups']:3d}  "
                f"VLM calls {r['vlm_calls']:3d}  floor {r['floor_s'] / 60:.1f} min  "
                f"(wall {r['wall_s']:.0f} s)",
                file=sys.stderr,
            )
    print(
        json.dumps(
            {
                "benchmark": "mission_time",
                "scene": "culvert-110",
                "latency_s": args.latency,
                "scale": args.scale,
                "results": results,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
