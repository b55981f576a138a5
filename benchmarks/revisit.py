"""Revisit of an aged culvert-110 against a blind re-inspection of it (issue 21).

Three simulated missions with the sim-oracle (its default error rates) at the same modelled
VLM latency: the first inspection of culvert-110 (seed 0), the same culvert 12 months later
(``sim age``: the cracking D08 widens by 0.6 mm, the wet stain D11 grows by 54 % of its area,
the spall D10 is repaired, two new defects; the second run's odometry starts 0.4 m off and
reads 0.5 % long) inspected blind and revisited (``inspect --revisit`` of the first run).

Prints field time of both and their ratio (target <= 0.70), the odometry offset found and its
error (target <= 0.1 m), the change calls against the aged truth (every one right), the
widening error (within max(0.2 mm, 25 %)) and the new defects found; JSON on the last line.

    PYTHONPATH=src python benchmarks/revisit.py [--camera-scale 0.5] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from culvert_vision.app import launch
from culvert_vision.config.loader import load_model
from culvert_vision.report import write_report
from culvert_vision.report.changes import evaluate_changes, write_run_changes
from culvert_vision.sim.aging import age_scene
from culvert_vision.sim.scene import SceneConfig, scene_config_yaml, scene_path


def _fly(opts: launch.LaunchOptions, out: Path, name: str) -> tuple[Path, float, float]:
    """Fly one mission into ``out/name``: (run folder, field time portal to portal, wall s)."""
    t0 = time.perf_counter()
    runner = launch.start(opts, out, run_dir=out / name)
    runner.run()
    if runner.state.phase != "done":
        raise SystemExit(f"{name}: mission ended {runner.state.phase}")
    return out / name, _summary(out / name)["field_time_s"], time.perf_counter() - t0


def _summary(run: Path) -> dict[str, float]:
    doc = json.loads((run / "findings.json").read_text())
    return {k: float(doc["summary"][k]) for k in ("field_time_s", "sim_time_s")}


ROBOT_ENTRIES = ("observation", "capture", "exited")


def breakdown(run: Path, speed_m_s: float = 0.3, settle_s: float = 5.0) -> dict[str, float]:
    """Where the robot's field time went, from the journal: standing idle for an answer (the
    robot's next work began only when a non-robot entry came, after its last work ended;
    the last wait before the exit is ``tail_s``), walking (the odometry's route at the
    rig's speed), the close-ups' settle, and the rest (slews, captures, the gait's stops)."""
    entries = [json.loads(line) for line in (run / "journal.jsonl").open()]
    end = x = walk = idle = tail = 0.0
    stops = 0
    answered: float | None = None
    for e in entries:
        t = float(e.get("t_sim_s", 0.0))
        if e["type"] in ROBOT_ENTRIES:
            ev = e["event"]
            nx = ev["frame"]["x_m"] if "frame" in ev else ev.get("capture", ev).get("x_m", x)
            wait = max(0.0, (answered or 0.0) - end)
            idle += wait
            tail = wait if e["type"] == "exited" else tail
            stops += e["type"] == "capture"
            walk += abs(float(nx) - x)
            x, end, answered = float(nx), t, None
        elif e["type"] not in ("mission_start", "start", "preflight", "mission_end"):
            answered = t if answered is None else max(answered, t)
    field = end
    return {
        "idle_s": round(idle, 1),
        "tail_s": round(tail, 1),
        "walk_m": round(walk, 1),
        "walk_s": round(walk / speed_m_s, 1),
        "settle_s": stops * settle_s,
        "other_s": round(field - idle - walk / speed_m_s - stops * settle_s, 1),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera-scale", type=float, default=0.5)
    ap.add_argument("--months", type=float, default=12.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--lag", type=int, default=1, help="new stops after this many waypoints")
    ap.add_argument("--age-seed", type=int, default=0, help="seed of the aging (new defects)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the blind and revisit runs")
    ap.add_argument(
        "--unpaced",
        action="store_true",
        help="new stops after the lag's known stops (the agenda before the paced one)",
    )
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="revisit-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_model(scene_path("culvert-110"), SceneConfig)
    aged = age_scene(
        cfg,
        months=args.months,
        seed=args.age_seed,
        odometry_offset_m=0.4,
        odometry_scale_error=0.005,
    )
    aged_path = out / "culvert-110-aged.yaml"
    aged_path.write_text(scene_config_yaml(aged))
    common = {"vlm": "sim-oracle", "camera_scale": args.camera_scale}
    first, t_first, w_first = _fly(
        launch.LaunchOptions.of(sim="culvert-110", seed=0, **common), out, "first"
    )
    write_report(first)  # condition.json: the earlier measurements
    _, t_blind, w_blind = _fly(
        launch.LaunchOptions.of(sim=str(aged_path), seed=args.seed, **common), out, "blind"
    )
    rev, t_rev, w_rev = _fly(
        launch.LaunchOptions.of(
            sim=str(aged_path),
            seed=args.seed,
            revisit=str(first),
            revisit_new_stop_lag=args.lag,
            revisit_paced=not args.unpaced,
            **common,
        ),
        out,
        "revisit",
    )
    write_run_changes(rev)
    ev = evaluate_changes(rev)
    ratio = t_rev / t_blind
    print(
        f"aged culvert-110 ({args.months:g} months, aging seed {args.age_seed}), camera scale "
        f"{args.camera_scale}, run seed {args.seed}"
    )
    m_blind, m_rev = (_summary(out / n)["sim_time_s"] for n in ("blind", "revisit"))
    print(
        f"field time (portal to portal): first {t_first:.0f} s, blind re-inspection "
        f"{t_blind:.0f} s, revisit {t_rev:.0f} s: {ratio:.0%} of blind (target <= 70 %); "
        f"findings written at {m_blind:.0f} s (blind), {m_rev:.0f} s (revisit)"
    )
    b_blind, b_rev = breakdown(out / "blind"), breakdown(out / "revisit")
    for name, b in (("blind", b_blind), ("revisit", b_rev)):
        print(
            f"  {name}: idle {b['idle_s']:.0f} s (last wait {b['tail_s']:.0f} s), walk "
            f"{b['walk_m']:.1f} m = {b['walk_s']:.0f} s, settle {b['settle_s']:.0f} s, "
            f"slews, captures and gait {b['other_s']:.0f} s"
        )
    print(
        f"odometry offset: found {ev['offset_found_m']:+.3f} m, true {ev['offset_true_m']:+.3f} "
        f"m, error {ev['offset_error_m']:.3f} m (target <= 0.1); scale error found "
        f"{100 * (ev['scale_found'] or 0):+.2f} %, true {100 * ev['scale_true']:+.2f} %"
    )
    print(
        f"change calls: {ev['calls_right']} of {ev['known']} right, "
        f"{ev['revisited']} of {ev['known']} revisited"
    )
    for r in ev["rows"]:
        print(f"  {r['previous_finding']:>8} ({r['truth']}): called {r['call']}, true {r['true']}")
    for w in ev["widening"]:
        print(
            f"  widening {w['truth']}: measured {w['widening_measured_mm']:+.2f} mm, true "
            f"{w['widening_true_mm']:+.2f} mm, within max(0.2 mm, 25 %): {w['widening_ok']}"
        )
    print(f"new defects: found {ev['new_found']} of {ev['new_true']} ({ev['new_calls']} new calls)")
    print(
        f"wall time: first {w_first:.0f} s, blind {w_blind:.0f} s, revisit {w_rev:.0f} s; "
        f"run folders under {out}"
    )
    result = {
        "field_time_blind_s": t_blind,
        "field_time_revisit_s": t_rev,
        "field_time_ratio": ratio,
        "mission_time_blind_s": m_blind,
        "mission_time_revisit_s": m_rev,
        "breakdown_blind": b_blind,
        "breakdown_revisit": b_rev,
        "offset_found_m": ev["offset_found_m"],
        "offset_error_m": ev["offset_error_m"],
        "scale_found": ev["scale_found"],
        "change_call_accuracy": ev["call_accuracy"],
        "revisited": ev["revisited"],
        "known": ev["known"],
        "widening": [
            {k: w[k] for k in ("truth", "widening_true_mm", "widening_measured_mm", "widening_ok")}
            for w in ev["widening"]
        ],
        "new_found": ev["new_found"],
        "new_true": ev["new_true"],
        "camera_scale": args.camera_scale,
        "age_seed": args.age_seed,
        "seed": args.seed,
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
