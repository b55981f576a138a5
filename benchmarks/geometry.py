"""Culvert fit and depth fusion on a full 1280 x 720 camera-1 frame.

Prints the median of several runs for each step; the last line is JSON.
Run: .venv/bin/python benchmarks/geometry.py
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable

import numpy as np

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry import CulvertCircle, apply_transform, fit_culvert
from culvert_vision.perception.fusion import fuse_box, ray_cylinder_depth


def median_time(fn: Callable[[], object], repeats: int = 7) -> float:
    fn()  # warm up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    rig = load_rig()
    cam = rig.camera1
    circle = CulvertCircle(0.6, 0.0, -0.15)
    rng = np.random.default_rng(0)
    T = rig.T_S_C1(0.0)
    uv = cam.pixel_grid().reshape(-1, 2)
    z = ray_cylinder_depth(uv, cam, T, circle)
    z = z * (1 + rng.normal(0, 0.01, z.shape))  # stereo-like noise
    z[rng.random(z.shape) < 0.1] = np.nan  # holes
    depth = z.reshape(cam.height, cam.width).astype(np.float32)

    ok = np.isfinite(z) & (z < 20)
    pts_S = apply_transform(T, cam.backproject(uv[ok], z[ok]))

    t_fit = median_time(lambda: fit_culvert(pts_S, rng=0))
    boxes = [
        [0.1, 0.1, 0.3, 0.3],
        [0.6, 0.2, 0.9, 0.6],
        [0.4, 0.7, 0.6, 0.95],
        [0.0, 0.0, 1.0, 1.0],
    ]
    t_fuse = median_time(lambda: [fuse_box(b, depth, cam, T, circle=circle) for b in boxes])
    t_fuse_full = median_time(
        lambda: fuse_box([0, 0, 1, 1], depth, cam, T, circle=circle, max_points=10**7)
    )
    fit = fit_culvert(pts_S, rng=0)
    out = {
        "frame": [cam.width, cam.height],
        "points": len(pts_S),
        "fit_s": t_fit,
        "fit_radius_error_mm": abs(fit.radius_m - 0.6) * 1000,
        "fusion_4_boxes_s": t_fuse,
        "fusion_full_frame_all_pixels_s": t_fuse_full,
    }
    print(f"culvert fit over {len(pts_S)} points: {t_fit * 1000:.1f} ms (median)")
    print(f"fusion of 4 boxes: {t_fuse * 1000:.1f} ms")
    print(f"fusion of the whole frame at every pixel: {t_fuse_full * 1000:.1f} ms")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
