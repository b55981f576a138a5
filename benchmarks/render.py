"""Simulator render times: a camera-1 frame (RGB + registered depth, 1280 x 720) and a camera-2
close-up (2448 x 2048) of the culvert-110 scene, with noise, lights on, defects in view.

Prints the median of several runs; the last line is JSON: {"camera1_s": .., "camera2_s": ..}.
Run on one core for the figures that matter (the targets are 0.25 s and 1.5 s):
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/render.py
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable

import numpy as np

from culvert_vision.config.rig import load_rig
from culvert_vision.sim.aim import view_defect
from culvert_vision.sim.render import DepthModel, LightState, SceneRenderer
from culvert_vision.sim.robot import FLOOD_G
from culvert_vision.sim.scene import load_scene


def median_time(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall time and median CPU time of this process (s): on a shared machine the CPU
    time is what one core would take."""
    fn()  # warm up (texture pyramids and ray caches)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def main() -> None:
    scene = load_scene("culvert-110")
    rig = load_rig()
    renderer = SceneRenderer(scene, seed=0)
    x1 = 10.0  # rust, corrosion, the junction and the concrete barrel in view

    def camera1() -> object:
        return renderer.render(
            rig.camera1,
            rig.T_S_C1(x1),
            lights=LightState(True, 0.0),
            flood_S=FLOOD_G + np.array([x1, 0.0, 0.0]),
            noise_key=("bench", 1),
            with_depth=True,
            depth_model=DepthModel(range_m=rig.depth_range_m),
        )

    pan, tilt, x2 = view_defect(rig, scene, scene.defect("D01"))  # the junction close-up
    T = rig.T_S_C2(pan, tilt, x2)

    def camera2() -> object:
        return renderer.render(
            rig.camera2,
            T,
            lights=LightState(True, 1.0),
            flood_S=FLOOD_G + np.array([x2, 0.0, 0.0]),
            inspection_S=T[:3, 3],
            inspection_dir_S=T[:3, 2],
            noise_key=("bench", 2),
        )

    t1, c1 = median_time(camera1, 7)
    t2, c2 = median_time(camera2, 3)
    print(
        f"camera-1 1280x720 RGB+depth: {t1 * 1000:.0f} ms wall, {c1 * 1000:.0f} ms CPU (median, 7)"
    )
    print(
        f"camera-2 2448x2048 RGB:       {t2 * 1000:.0f} ms wall, {c2 * 1000:.0f} ms CPU (median, 3)"
    )
    print(
        json.dumps(
            {
                "camera1_s": round(t1, 4),
                "camera2_s": round(t2, 4),
                "camera1_cpu_s": round(c1, 4),
                "camera2_cpu_s": round(c2, 4),
            }
        )
    )


if __name__ == "__main__":
    main()
