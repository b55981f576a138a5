"""Condition coding against the simulator's truth, full scenes at full camera-2 resolution:
a close-up survey of every wall defect of ``condition-check`` (cracks of 0.2, 0.8 and 2.0 mm,
spalls and stains of known sizes) and of ``culvert-110``, each close-up measured and coded,
then the per-defect table of ``culvert-vision evaluate`` (measured vs true crack width, sizes,
condition states) and the time a close-up's measurement takes.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/condition.py [--scenes NAME,NAME]

The last line is JSON: {"<scene>": {"cs_agreement": .., "width_within_tolerance": ..,
"size_within_20pct": .., "median_measure_s": ..}}.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.app.survey import write_closeup_survey
from culvert_vision.condition.evaluate import evaluation_text
from culvert_vision.condition.run import assess_run
from culvert_vision.report.evaluation import evaluate_run
from culvert_vision.sim.scene import load_scene


def one_scene(name: str, root: Path) -> dict[str, Any]:
    run = root / name
    t0 = time.perf_counter()
    write_closeup_survey(load_scene(name), run, v2=True)
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    rep = assess_run(run)
    t_measure = time.perf_counter() - t0
    n = sum(1 for c in rep.coded if c.measurement is not None)
    ev = evaluate_run(run, rep)["condition"]
    print(f"== {name}: {len(rep.coded)} close-ups rendered in {t_render:.1f} s, "
          f"{n} measured in {t_measure:.1f} s ({t_measure / max(n, 1):.2f} s each)")  # fmt: skip
    for line in evaluation_text(ev):
        print(line)
    s = rep.summary
    print(
        f"suggested NBI {s.nbi.rating} ({s.nbi.rule}); NYSDOT {s.nysdot.rating} "
        f"({s.nysdot.rule}); PACP quick rating {s.quick_rating}"
    )
    errs = [r["width_error_mm"] for r in ev["defects"] if r.get("width_error_mm") is not None]
    sizes = [
        abs(r[k])
        for r in ev["defects"]
        for k in ("along_mm_error_pct", "around_mm_error_pct")
        if r.get(k) is not None
    ]
    return {
        "cs_agreement": ev["cs_agreement"],
        "cs_compared": ev["cs_compared"],
        "width_within_tolerance": ev["width_within_tolerance"],
        "widths_compared": ev["widths_compared"],
        "size_within_20pct": ev["size_within_20pct"],
        "sizes_compared": ev["sizes_compared"],
        "median_abs_width_error_mm": float(np.median(np.abs(errs))) if errs else None,
        "median_abs_size_error_pct": float(np.median(sizes)) if sizes else None,
        "measure_s_per_closeup": t_measure / max(n, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="condition-check,culvert-110")
    args = ap.parse_args()
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="cv-condition-") as tmp:
        for name in args.scenes.split(","):
            out[name] = one_scene(name, Path(tmp))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
