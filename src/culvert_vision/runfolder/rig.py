"""The rig a mission flew, written into ``mission.json`` exactly and read back exactly.

``mission.json``'s ``rig`` is the :class:`~culvert_vision.geometry.rig.Rig` itself in SI units
and radians (every field, mounts and keep-out included; JSON floats round-trip bit for bit),
tagged ``"schema": "culvert-vision/rig/1"``. So a custom ``--rig`` read back by the report,
the evaluation or the history equals what was flown (the resolution scaling of fast runs
included), never the shipped default rig's mounts.

Older run folders still read: a rig config mapping (the YAML layout), a path to a rig file,
or the summary earlier versions wrote (intrinsics, limits in degrees, speed, settle, slew; no
mounts), which is laid over the default rig with a note saying so.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from culvert_vision.config.loader import ConfigError, validate
from culvert_vision.config.rig import RigConfig, load_rig
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import RIG_FIELDS_ADDED, Rig
from culvert_vision.runfolder.codec import decode, encode
from culvert_vision.runfolder.errors import RunFolderError
from culvert_vision.runfolder.layout import MISSION_JSON, RIG_SCHEMA
from culvert_vision.runfolder.mission import read_json_object


class RigRecordError(RunFolderError):
    """A ``mission.json`` rig record that cannot be decoded (names the field)."""


def rig_to_json(rig: Rig) -> dict[str, Any]:
    """The rig as ``mission.json`` records it (exact; see the module docstring)."""
    return {"schema": RIG_SCHEMA, **encode(rig)}


def rig_from_json(data: dict[str, Any], source: str = "mission.json:rig") -> Rig:
    """Inverse of :func:`rig_to_json`; raises :class:`RigRecordError` naming the bad field."""
    if data.get("schema") != RIG_SCHEMA:
        raise RigRecordError(f"{source}: schema {data.get('schema')!r} is not {RIG_SCHEMA!r}")
    body = {k: v for k, v in data.items() if k != "schema"}
    names = {f.name for f in dataclasses.fields(Rig)}
    unknown = sorted(set(body) - names)
    if unknown:
        raise RigRecordError(f"{source}: unknown field(s) {', '.join(unknown)}")
    body = {**RIG_FIELDS_ADDED, **body}  # recorded before these fields existed
    missing = sorted(names - set(body))
    if missing:  # a default here would be a rig that was not flown
        raise RigRecordError(f"{source}: missing field(s) {', '.join(missing)}")
    try:
        rig: Rig = decode(Rig, body)
    except (TypeError, ValueError, KeyError) as exc:
        raise RigRecordError(f"{source}: {exc}") from None
    return rig


def _camera(spec: Any, base: PinholeCamera) -> PinholeCamera:
    if not isinstance(spec, dict):
        return base
    keys = ("width", "height", "fx", "fy", "cx", "cy")
    if not all(isinstance(spec.get(k), int | float) for k in keys):
        return base
    return PinholeCamera.from_mapping(spec)


def _limits_rad(spec: Any, base: tuple[float, float]) -> tuple[float, float]:
    if isinstance(spec, list | tuple) and len(spec) == 2:
        return (math.radians(float(spec[0])), math.radians(float(spec[1])))
    return base


def _number(spec: Any, base: float, scale: float = 1.0) -> float:
    if isinstance(spec, int | float) and not isinstance(spec, bool) and math.isfinite(spec):
        return float(spec) * scale
    return base


def _legacy_summary(spec: dict[str, Any], default: Rig) -> Rig:
    rig = dataclasses.replace(
        default,
        camera1=_camera(spec.get("camera1"), default.camera1),
        camera2=_camera(spec.get("camera2"), default.camera2),
        pan_limits_rad=_limits_rad(spec.get("pan_limits_deg"), default.pan_limits_rad),
        tilt_limits_rad=_limits_rad(spec.get("tilt_limits_deg"), default.tilt_limits_rad),
        settle_s=_number(spec.get("settle_s"), default.settle_s),
        base_speed_m_s=_number(spec.get("base_speed_m_s"), default.base_speed_m_s),
        slew_rad_s=_number(spec.get("slew_deg_s"), default.slew_rad_s, math.pi / 180.0),
    )
    if isinstance(spec.get("name"), str):
        rig = dataclasses.replace(rig, name=spec["name"])
    return rig


def rig_from_mission(mission: dict[str, Any] | None) -> tuple[Rig, str | None]:
    """The rig of a decoded ``mission.json`` and a note when it is not exactly what was flown
    (no rig recorded, an older summary without mounts, or a record that does not decode)."""
    spec = (mission or {}).get("rig")
    if isinstance(spec, dict) and spec.get("schema") == RIG_SCHEMA:
        try:
            return rig_from_json(spec), None
        except RigRecordError as exc:
            return load_rig(), f"{exc}; default rig assumed"
    default = load_rig()
    if spec is None:
        return default, "mission.json records no rig; default rig assumed"
    try:
        if isinstance(spec, str) and Path(spec).is_file():
            return load_rig(spec), None
        if isinstance(spec, dict) and "gimbal" in spec:
            return validate(spec, RigConfig, "mission.json:rig").to_rig(), None
        if isinstance(spec, dict):
            return (
                _legacy_summary(spec, default),
                "mission.json rig is an older summary without mounts; "
                "the default rig's camera mounts and keep-out assumed",
            )
    except (ConfigError, ValueError, TypeError) as exc:
        return (
            default,
            f"mission.json rig not usable ({str(exc).splitlines()[0]}); default rig assumed",
        )
    return default, "mission.json rig not recognised; default rig assumed"


def rig_of_run(run_dir: str | Path) -> tuple[Rig, str | None]:
    """The rig a run used, from its ``mission.json`` (see :func:`rig_from_mission`)."""
    return rig_from_mission(read_json_object(Path(run_dir) / MISSION_JSON, []))
