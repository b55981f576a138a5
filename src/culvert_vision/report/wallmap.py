"""The unrolled map of the culvert wall as inline SVG: x along the culvert across the page,
clock position down the page, cut along the invert (6 o'clock at the top and bottom edges) so
the crown, where scaling and seepage show, sits mid-map and patches across the crown are whole.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape

from culvert_vision.report.images import label_hex

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class MapItem:
    """One thing on the map: a wall patch (x, angle from the crown, end may exceed 2 pi)."""

    x_min: float
    x_max: float
    a_start: float
    a_end: float
    number: str = ""
    href: str | None = None
    title: str = ""
    label: str | None = None
    truth: bool = False


@dataclass(frozen=True)
class Shade:
    """A shaded wall patch under the findings (the coverage map): x range, arc, fill."""

    x_min: float
    x_max: float
    a_start: float
    a_end: float
    fill: str
    title: str = ""


def _u(angle: float) -> float:
    """Map coordinate down the page, 0 at the top edge (invert), pi at the crown."""
    return (angle - math.pi) % TWO_PI


@dataclass(frozen=True)
class _Page:
    """Where the unrolled wall lies on the page: ``px_m`` pixels a metre along x, the wall's
    box (``left``, ``top``, ``W``, ``H``) and the whole view (``vw``, ``vh``)."""

    L: float
    px_m: float
    left: float = 56.0
    top: float = 18.0
    right: float = 16.0
    bottom: float = 40.0
    H: float = 260.0
    min_px_m: float = 12.0  # below this the map scrolls sideways instead of shrinking further

    @property
    def W(self) -> float:
        return self.L * self.px_m

    @property
    def vw(self) -> float:
        return self.left + self.W + self.right

    @property
    def vh(self) -> float:
        return self.top + self.H + self.bottom

    def X(self, x: float) -> float:
        return self.left + x * self.px_m

    def Y(self, u: float) -> float:
        return self.top + u / TWO_PI * self.H

    def rects(self, it: MapItem) -> list[tuple[float, float, float, float]]:
        """(x, y, width, height) of the item's patch, two where it crosses the invert."""
        width = min(max(it.a_end - it.a_start, 0.0), TWO_PI)
        u0 = _u(it.a_start)
        spans = [(u0, min(u0 + width, TWO_PI))]
        if u0 + width > TWO_PI:  # split where the map is cut (the invert)
            spans.append((0.0, u0 + width - TWO_PI))
        x0, x1 = self.X(it.x_min), self.X(it.x_max)
        if x1 - x0 < 5:  # keep small patches visible
            c = 0.5 * (x0 + x1)
            x0, x1 = c - 2.5, c + 2.5
        return [(x0, self.Y(a), x1 - x0, max(self.Y(b) - self.Y(a), 3.0)) for a, b in spans]


def wall_map_svg(
    items: Sequence[MapItem],
    length_m: float,
    *,
    waypoints_x: Sequence[float] = (),
    shades: Sequence[Shade] = (),
) -> str:
    """SVG text of the unrolled wall, ``shades`` (the coverage map) under the findings. Every
    text is escaped; hrefs must be '#anchor' links."""
    L = max(float(length_m), 1.0)
    pg = _Page(L=L, px_m=min(max(1000.0 / L, 18.0), 120.0))
    out: list[str] = [
        f'<svg class="wallmap" xmlns="http://www.w3.org/2000/svg" '
        f'viewBox="0 0 {pg.vw:.0f} {pg.vh:.0f}" '
        f'style="min-width:{pg.left + pg.right + L * pg.min_px_m:.0f}px" role="img" '
        'aria-label="Unrolled map of the culvert wall">',
        f'<rect x="{pg.left}" y="{pg.top}" width="{pg.W:.1f}" height="{pg.H:.1f}" class="wall"/>',
    ]
    for sh in shades:
        y0, y1 = sorted((_u(sh.a_start), _u(sh.a_start) + (sh.a_end - sh.a_start)))
        out.append(
            f'<rect x="{pg.X(sh.x_min):.1f}" y="{pg.Y(y0):.1f}" '
            f'width="{pg.X(sh.x_max) - pg.X(sh.x_min):.1f}" '
            f'height="{pg.Y(y1) - pg.Y(y0):.1f}" fill="{escape(sh.fill)}" class="cov"/>'
        )
    out += _hours(pg)
    out += _distances(pg, waypoints_x)
    out += _truth(pg, [i for i in items if i.truth])
    out += _findings(pg, [i for i in items if not i.truth])
    out.append("</svg>")
    return "\n".join(out)


def _hours(pg: _Page) -> list[str]:
    """Bands: invert (water) near the edges, crown in the middle; hour lines every 3 h."""
    left, top, W, H = pg.left, pg.top, pg.W, pg.H
    band = H / 12.0
    out = [f'<rect x="{left}" y="{top}" width="{W:.1f}" height="{band:.1f}" class="invert"/>']
    out.append(
        f'<rect x="{left}" y="{top + H - band:.1f}" width="{W:.1f}" height="{band:.1f}" '
        'class="invert"/>'
    )
    for k, (hour, side) in enumerate(
        ((6, "invert"), (9, "left"), (12, "crown"), (3, "right"), (6, "invert"))
    ):
        y = pg.Y(k * math.pi / 2)
        out.append(
            f'<line x1="{left}" y1="{y:.1f}" x2="{left + W:.1f}" y2="{y:.1f}" class="hour"/>'
        )
        out.append(
            f'<text x="{left - 6}" y="{y + 4:.1f}" class="axis" text-anchor="end">{hour}:00</text>'
        )
        if 0 < k < 4:
            out.append(f'<text x="{left + 4}" y="{y - 3:.1f}" class="side">{side}</text>')
    return out


def _distances(pg: _Page, waypoints_x: Sequence[float]) -> list[str]:
    """The x axis (ticks, labels, its title) and the waypoints' lines."""
    L, top, H, X = pg.L, pg.top, pg.H, pg.X
    out = []
    step = next(s for s in (1, 2, 5, 10, 20, 50, 100) if L / s <= 14)
    x = 0.0
    while x <= L + 1e-9:
        out.append(
            f'<line x1="{X(x):.1f}" y1="{top + H:.1f}" x2="{X(x):.1f}" '
            f'y2="{top + H + 5:.1f}" class="tick"/>'
        )
        out.append(
            f'<text x="{X(x):.1f}" y="{top + H + 18:.1f}" class="axis" '
            f'text-anchor="middle">{x:g}</text>'
        )
        x += step
    out.append(
        f'<text x="{pg.left + pg.W / 2:.1f}" y="{pg.vh - 4:.1f}" class="axis" '
        'text-anchor="middle">distance from the portal, x (m)</text>'
    )
    for wx in waypoints_x:
        if 0 <= wx <= L:
            out.append(
                f'<line x1="{X(wx):.1f}" y1="{top}" x2="{X(wx):.1f}" '
                f'y2="{top + H:.1f}" class="wp"/>'
            )
    return out


def _truth(pg: _Page, truth: Sequence[MapItem]) -> list[str]:
    return [
        f'<rect x="{rx:.1f}" y="{ry:.1f}" width="{rw:.1f}" height="{rh:.1f}" class="truth">'
        f"<title>{escape(it.title)}</title></rect>"
        for it in truth
        for rx, ry, rw, rh in pg.rects(it)
    ]


def _link(it: MapItem, body: str) -> str:
    body = f"<title>{escape(it.title)}</title>" + body
    if it.href:
        return f'<a href="{escape(it.href)}" class="maplink">{body}</a>'
    return f"<g>{body}</g>"


def _findings(pg: _Page, rois: Sequence[MapItem]) -> list[str]:
    """Patches largest first so small ones stay on top; then every pin above every patch."""

    def area(it: MapItem) -> float:
        return (it.x_max - it.x_min) * (it.a_end - it.a_start)

    out = []
    for it in sorted(rois, key=area, reverse=True):
        col = label_hex(it.label)
        big = " big" if it.x_max - it.x_min > 3.0 else ""  # metres: no ROI is that long
        out.append(
            _link(
                it,
                "".join(
                    f'<rect x="{rx:.1f}" y="{ry:.1f}" width="{rw:.1f}" height="{rh:.1f}" '
                    f'class="roi{big}" fill="{col}" stroke="{col}"/>'
                    for rx, ry, rw, rh in pg.rects(it)
                ),
            )
        )
    for it in rois:
        col = label_hex(it.label)
        cx = 0.5 * (pg.X(it.x_min) + pg.X(it.x_max))
        cy = pg.Y(_u(0.5 * (it.a_start + it.a_end)))
        out.append(
            _link(
                it,
                f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="9" class="pin" fill="{col}"/>'
                f'<text x="{cx:.1f}" y="{cy + 3.5:.1f}" class="pintext" text-anchor="middle">'
                f"{escape(it.number)}</text>",
            )
        )
    return out
