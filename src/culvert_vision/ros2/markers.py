"""ROIs and viewpoints of a mission as ``visualization_msgs/MarkerArray`` (RViz, Foxglove), in
the culvert frame: each ROI's wall outline as a closed line strip coloured by its assessment,
its id as text, and each planned camera-2 viewpoint as an arrow along the optical axis."""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from culvert_vision.geometry.rig import Rig

#: assessment label -> RGBA; None: not assessed (yet)
LABEL_COLOURS: dict[str | None, tuple[float, float, float, float]] = {
    "Confirmed": (0.85, 0.1, 0.1, 1.0),
    "Partially Confirmed": (1.0, 0.6, 0.0, 1.0),
    "Not Confirmed": (0.5, 0.5, 0.5, 1.0),
    None: (0.1, 0.6, 1.0, 1.0),
}


def _pt(p: Any) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _colour(rgba: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def mission_markers(state: Any, rig: Rig, frame_id: str, stamp: Any) -> MarkerArray:
    """Markers for every ROI and viewpoint a :class:`MissionState` knows. Ids are stable
    (the ROI's position in id order), so a re-publish replaces rather than adds."""
    out = MarkerArray()
    clear = Marker()
    clear.action = Marker.DELETEALL
    out.markers.append(clear)

    def base(ns: str, mid: int, kind: int) -> Marker:
        m = Marker()
        m.header.frame_id, m.header.stamp = frame_id, stamp
        m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.lifetime = Duration()
        return m

    rois = sorted(state.rois.values(), key=lambda r: r.id)
    for i, r in enumerate(rois):
        if r.id in state.merged_into or not r.outline_S:
            continue
        a = state.assessments.get(r.id)
        rgba = LABEL_COLOURS.get(a.label if a is not None else None, LABEL_COLOURS[None])
        line = base("rois", i, Marker.LINE_STRIP)
        line.scale.x = 0.01
        line.color = _colour(rgba)
        pts = [_pt(p) for p in r.outline_S]
        line.points = [*pts, pts[0]]
        out.markers.append(line)
        if r.center_S is not None:
            text = base("roi_ids", i, Marker.TEXT_VIEW_FACING)
            text.pose.position = _pt(r.center_S)
            text.scale.z = 0.06
            text.color = _colour(rgba)
            text.text = r.id if a is None or a.label is None else f"{r.id}: {a.label}"
            out.markers.append(text)
    vid = 0
    for k in sorted(state.plans):
        for v in state.plans[k].viewpoints:
            if not v.feasible:
                continue
            T = rig.T_S_C2(v.pan_rad, v.tilt_rad, v.x_m)
            c, z = T[:3, 3], T[:3, 2]
            arrow = base("viewpoints", vid, Marker.ARROW)
            arrow.points = [_pt(c), _pt(c + 0.25 * np.asarray(z))]
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.015, 0.03, 0.04
            arrow.color = _colour((0.2, 0.8, 0.2, 1.0))
            arrow.text = v.roi_id
            out.markers.append(arrow)
            vid += 1
    return out
