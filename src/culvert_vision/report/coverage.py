"""The coverage map of a run (``coverage.json``) in the report: shaded cells on the wall map
(what camera-1 saw at a usable resolution, what camera-2 imaged) and a table of the shares of
the wall seen at each resolution."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from culvert_vision.report.wallmap import Shade

#: (camera, finest mm/px of the class, fill, text) per shade, drawn in this order (camera-2
#: over camera-1). Camera-1's classes are what a proposer can read; camera-2's what a close-up
#: measures.
CLASSES: tuple[tuple[str, float, str, str], ...] = (
    ("camera1", 20.0, "#dbe7f3", "camera-1 at ≤ 20 mm/px"),
    ("camera1", 5.0, "#a9c6e4", "camera-1 at ≤ 5 mm/px"),
    ("camera2", 2.0, "#b8e0b0", "camera-2 at ≤ 2 mm/px"),
    ("camera2", 0.5, "#5cb85c", "camera-2 at ≤ 0.5 mm/px"),
)


@dataclass(frozen=True)
class CoveragePanel:
    """The report's coverage table: per camera the share of the wall (water excluded) seen at
    or under each resolution, and the legend of the map's shades."""

    thresholds: list[str]
    rows: list[tuple[str, int, list[str], str]]  # camera, images, shares (text), any
    legend: list[tuple[str, str]]  # fill, text


def coverage_shades(doc: dict[str, Any]) -> list[Shade]:
    """Cells of the coverage grid as wall-map shades, runs of equal class along x merged."""
    g = doc["grid"]
    x0, cx, nx, na = float(g["x0_m"]), float(g["cell_x_m"]), int(g["nx"]), int(g["n_around"])
    da = 2 * math.pi / na
    out: list[Shade] = []
    for cam, limit, fill, text in CLASSES:
        c = doc["cameras"].get(cam)
        if c is None:
            continue
        best = c["best_mm"]
        for j in range(na):
            i = 0
            while i < nx:
                v = best[i][j]
                if v is None or v > limit:
                    i += 1
                    continue
                k = i
                while k + 1 < nx and best[k + 1][j] is not None and best[k + 1][j] <= limit:
                    k += 1
                out.append(Shade(x0 + i * cx, x0 + (k + 1) * cx, j * da, (j + 1) * da, fill, text))
                i = k + 1
    return out


def coverage_panel(doc: dict[str, Any]) -> CoveragePanel:
    ths = [f"{t:g}" for t in doc.get("thresholds_mm", [])]
    rows = []
    for cam in ("camera1", "camera2"):
        c = doc["cameras"].get(cam)
        if c is None:
            continue
        sh = c.get("shares", {})
        rows.append(
            (
                cam.replace("camera", "camera-"),
                int(c.get("images", 0)),
                [f"{100 * float(sh.get(t, 0.0)):.1f} %" for t in ths],
                f"{100 * float(sh.get('any', 0.0)):.1f} %",
            )
        )
    return CoveragePanel(ths, rows, [(fill, text) for _, _, fill, text in CLASSES])
