"""What the mission knows, as plain JSON-able frozen records, and a codec for them.

Everything the controller decides on is one of these records, so that the journal can write it
and a resumed mission can read it back and fold it through the same pure transitions. Records
hold floats, strings, tuples and other records only (no numpy), angles in radians.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any

Point3 = tuple[float, float, float]


@dataclass(frozen=True)
class FrameRecord:
    """A camera-1 observation written to disk (paths relative to the run folder)."""

    waypoint: int
    x_m: float  # odometry x at capture
    path: str
    sha256: str
    depth_path: str | None
    depth_sha256: str | None
    truth_path: str | None
    stamp_s: float
    width: int
    height: int
    T_S_C1: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Hypothesis:
    """One parsed ROI of a proposal (the journal's copy of a ``RoiProposal``)."""

    box: tuple[float, float, float, float]
    rationale: str
    follow_up_probability: float
    confidence: float | None = None
    label: str | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ProposalRecord:
    """A proposer's answer for one waypoint. ``role`` is "primary" (the configured proposer)
    or "fallback" (the offline proposer after a failure)."""

    waypoint: int
    role: str
    backend: str
    model: str | None
    prompt: str | None
    box_format: str | None
    rois: tuple[Hypothesis, ...]
    failure_kind: str | None
    failure_message: str | None
    raw: str | None
    latency_s: float

    @property
    def ok(self) -> bool:
        return self.failure_kind is None


@dataclass(frozen=True)
class FitRecord:
    """The culvert section used at a waypoint; ``source`` is "fit", "previous" or "nominal"."""

    waypoint: int
    radius_m: float
    center_y_m: float
    center_z_m: float
    source: str
    rms_m: float | None = None
    arc_deg: float | None = None
    n_inliers: int | None = None
    warning: str | None = None
    water_z_m: float | None = None  # the standing water's surface (z_S), None when dry


@dataclass(frozen=True)
class Extent:
    """A wall patch in unrolled coordinates: x range and the arc [start, end] (rad, wall-angle
    convention, start in [0, 2 pi), end >= start, possibly past 2 pi when it wraps the crown)."""

    x_min_m: float
    x_max_m: float
    angle_start_rad: float
    angle_end_rad: float


@dataclass(frozen=True)
class RoiRecord:
    """A fused ROI: the hypothesis placed on the wall in the CCF."""

    id: str
    waypoint: int
    index: int
    hypothesis: Hypothesis
    outline_S: tuple[Point3, ...]
    center_S: Point3 | None
    extent: Extent | None
    size_m: tuple[float, float] | None
    clock_h: float | None
    depth_median_m: float | None
    warnings: tuple[str, ...] = ()

    @property
    def placed(self) -> bool:
        return self.extent is not None and len(self.outline_S) > 0


@dataclass(frozen=True)
class ViewpointRecord:
    roi_id: str
    feasible: bool
    reason: str | None
    pan_rad: float
    tilt_rad: float
    x_m: float
    cost: float
    terms: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class StopRecord:
    """One close-up: base at ``x_m``, gimbal at (pan, tilt), imaging ``roi_ids``."""

    id: str
    waypoint: int
    x_m: float
    pan_rad: float
    tilt_rad: float
    roi_ids: tuple[str, ...]


@dataclass(frozen=True)
class PlanRecord:
    waypoint: int
    viewpoints: tuple[ViewpointRecord, ...]
    stops: tuple[StopRecord, ...]


@dataclass(frozen=True)
class CaptureRecord:
    """A camera-2 close-up written to disk at a stop."""

    stop_id: str
    roi_ids: tuple[str, ...]
    path: str
    sha256: str
    truth_path: str | None
    pan_rad: float
    tilt_rad: float
    x_m: float
    stamp_s: float
    width: int
    height: int
    requested_pan_rad: float
    requested_tilt_rad: float
    T_S_C2: tuple[tuple[float, ...], ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class AssessmentRecord:
    roi_id: str
    role: str
    backend: str
    model: str | None
    prompt: str | None
    label: str | None
    description: str
    failure_kind: str | None
    failure_message: str | None
    raw: str | None
    latency_s: float

    @property
    def ok(self) -> bool:
        return self.failure_kind is None and self.label is not None


# -- codec ---------------------------------------------------------------------------------------


def encode(obj: Any) -> Any:
    """A record (or tuple/dict of them) as JSON-able data; floats stay floats."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: encode(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [encode(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): encode(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):  # NaN and inf have no JSON form
        return None
    return obj


def decode(tp: Any, data: Any) -> Any:
    """Inverse of :func:`encode` for the type ``tp`` (a record class or a typing form)."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return data
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if data is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return decode(a, data)
            except (TypeError, ValueError, KeyError):
                continue
        raise ValueError(f"cannot decode {data!r} as {tp}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(data, list | tuple):
            raise TypeError(f"expected a list for {tp}, got {type(data).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(decode(args[0], v) for v in data)
        if len(args) != len(data):
            raise ValueError(f"expected {len(args)} items for {tp}, got {len(data)}")
        return tuple(decode(a, v) for a, v in zip(args, data, strict=True))
    if origin is dict:
        _, vt = typing.get_args(tp)
        return {str(k): decode(vt, v) for k, v in data.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(data, dict):
            raise TypeError(f"expected an object for {tp.__name__}, got {type(data).__name__}")
        hints = typing.get_type_hints(tp)
        kwargs = {
            f.name: decode(hints[f.name], data[f.name])
            for f in dataclasses.fields(tp)
            if f.name in data
        }
        return tp(**kwargs)
    if tp is float:
        if data is None:
            return float("nan")
        if isinstance(data, bool) or not isinstance(data, int | float):
            raise TypeError(f"expected a number, got {data!r}")
        return float(data)
    if tp is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise TypeError(f"expected an integer, got {data!r}")
        return data
    if tp is str:
        if not isinstance(data, str):
            raise TypeError(f"expected a string, got {data!r}")
        return data
    if tp is bool:
        if not isinstance(data, bool):
            raise TypeError(f"expected true/false, got {data!r}")
        return data
    return data
