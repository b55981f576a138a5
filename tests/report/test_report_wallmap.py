from __future__ import annotations

import math
import re

from culvert_vision.report.wallmap import MapItem, wall_map_svg


def _rects(svg: str) -> list[tuple[float, float, float, float]]:
    return [
        (float(m[0]), float(m[1]), float(m[2]), float(m[3]))
        for m in re.findall(
            r'<rect x="([\d.]+)" y="([\d.]+)" width="([\d.]+)" height="([\d.]+)" class="roi', svg
        )
    ]


def test_patch_across_the_crown_is_one_rectangle_mid_map() -> None:
    svg = wall_map_svg([MapItem(1.0, 2.0, 2 * math.pi - 0.3, 2 * math.pi + 0.3, number="1")], 10.0)
    (r,) = _rects(svg)
    top, height = 18.0, 260.0
    mid = top + height / 2  # the crown
    assert r[1] < mid < r[1] + r[3]


def test_patch_across_the_invert_is_split_at_the_edges() -> None:
    svg = wall_map_svg([MapItem(1.0, 2.0, math.pi - 0.3, math.pi + 0.3, number="1")], 10.0)
    rs = _rects(svg)
    assert len(rs) == 2
    ys = sorted(r[1] for r in rs)
    assert ys[0] == 18.0  # one part hangs from the top edge, the other sits on the bottom edge
    assert max(r[1] + r[3] for r in rs) == 18.0 + 260.0


def test_titles_and_links_are_escaped() -> None:
    svg = wall_map_svg(
        [MapItem(1.0, 2.0, 0.1, 0.2, number="<b>", href='#a"onmouseover="x', title="<script>")], 5.0
    )
    assert "<script>" not in svg and "&lt;script&gt;" in svg
    assert 'onmouseover="x' not in svg and "&lt;b&gt;" in svg
