"""The rig study's configuration (YAML): the sweep of rig designs, the culverts they are
tried in and the target a design is picked for. Every bad value is refused with the key.

A design is one combination of the sweep's lists (their Cartesian product), each list one
design parameter::

    sweep:
      mount_height_m: [0.55, 0.65]      # gimbal centre above the invert
      mount_lateral_m: [0.0]            # gimbal centre off the culvert's axis (+ left)
      pan_limit_deg: [60, 90, 180]      # symmetric pan limits, at most 180
      tilt_limit_deg: [22.5, 45]        # symmetric tilt limits, at most 90
      lens:                             # camera-2 lens and sensor
        - {focal_mm: 8, pixel_um: 3.45, width_px: 2448, height_px: 2048}
      camera1_hfov_deg: [110]           # camera-1's horizontal field of view
      settle_s: [5.0]
      speed_m_s: [0.3]
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from culvert_vision.config.loader import load_model


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Lens(_Strict):
    """Camera-2's lens and sensor; its field of view follows from them."""

    name: str = ""
    focal_mm: float | None = None
    pixel_um: float | None = None
    width_px: int = Field(default=2448, gt=0)
    height_px: int = Field(default=2048, gt=0)

    @model_validator(mode="after")
    def _fov(self) -> Lens:
        if self.focal_mm is None or self.pixel_um is None:
            raise ValueError(
                "a lens needs focal_mm and pixel_um (its field of view follows from them); "
                f"got focal_mm={self.focal_mm}, pixel_um={self.pixel_um}"
            )
        if not (self.focal_mm > 0 and self.pixel_um > 0):
            raise ValueError(
                f"focal_mm and pixel_um must be > 0 (no field of view otherwise); got "
                f"{self.focal_mm}, {self.pixel_um}"
            )
        return self

    @property
    def fx_px(self) -> float:
        assert self.focal_mm is not None and self.pixel_um is not None
        return self.focal_mm * 1000.0 / self.pixel_um

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2 * math.atan(0.5 * self.width_px / self.fx_px))

    @property
    def label(self) -> str:
        return self.name or f"{self.focal_mm:g} mm/{self.pixel_um:g} um"


def _nonempty(v: list[Any], key: str) -> list[Any]:
    if not v:
        raise ValueError(f"sweep.{key} is empty: give at least one value")
    return v


class Sweep(_Strict):
    mount_height_m: list[float] = [0.65]
    mount_lateral_m: list[float] = [0.0]
    pan_limit_deg: list[float] = [60.0]
    tilt_limit_deg: list[float] = [22.5]
    lens: list[Lens] = [Lens(focal_mm=8.0, pixel_um=3.45)]
    camera1_hfov_deg: list[float] = [101.0]
    settle_s: list[float] = [5.0]
    speed_m_s: list[float] = [0.3]

    @field_validator("*", mode="after")
    @classmethod
    def _not_empty(cls, v: list[Any], info: Any) -> list[Any]:
        return _nonempty(v, str(info.field_name))

    @field_validator("pan_limit_deg")
    @classmethod
    def _pan(cls, v: list[float]) -> list[float]:
        bad = [p for p in v if not 0 < p <= 180]
        if bad:
            raise ValueError(f"pan limits must be in (0, 180] degrees, got {bad}")
        return v

    @field_validator("tilt_limit_deg")
    @classmethod
    def _tilt(cls, v: list[float]) -> list[float]:
        bad = [t for t in v if not 0 < t <= 90]
        if bad:
            raise ValueError(f"tilt limits must be in (0, 90] degrees, got {bad}")
        return v

    @field_validator("camera1_hfov_deg")
    @classmethod
    def _hfov(cls, v: list[float]) -> list[float]:
        bad = [h for h in v if not 0 < h < 180]
        if bad:
            raise ValueError(f"camera-1 fields of view must be in (0, 180) degrees, got {bad}")
        return v

    @field_validator("mount_height_m", "settle_s", "speed_m_s")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        bad = [x for x in v if not x > 0]
        if bad:
            raise ValueError(f"values must be > 0, got {bad}")
        return v

    def designs(self) -> list[dict[str, Any]]:
        """Every combination, in a stable order (the last key varies fastest)."""
        keys = list(type(self).model_fields)
        return [
            dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(getattr(self, k) for k in keys))
        ]


class Target(_Strict):
    """What a design is picked for: the finest resolution a close-up must reach, and the share
    of the wall camera-2 must reach at it; the best design is the fastest that meets both."""

    mm_per_px: float = Field(default=0.5, gt=0)
    min_reachable_share: float = Field(default=0.6, ge=0, le=1)


class StudyConfig(_Strict):
    name: str = "rig-study"
    diameters_m: list[float] = Field(default=[0.9, 1.2, 1.8])
    scenes_per_diameter: int = Field(default=1, ge=1, le=20)
    scene_length_m: float = Field(default=20.0, gt=2)
    defects_per_scene: int = Field(default=8, ge=1, le=40)
    waypoint_spacing_m: float = Field(default=5.0, gt=0)
    water_depth_m: float = Field(default=0.15, ge=0)
    seed: int = 0
    target: Target = Target()
    #: The paper's rig, always studied (so that the front can be compared with it).
    include_paper_rig: bool = True
    sweep: Sweep = Sweep()

    @field_validator("diameters_m")
    @classmethod
    def _diameters(cls, v: list[float]) -> list[float]:
        _nonempty(v, "diameters_m")
        bad = [d for d in v if not 0.3 <= d <= 6.0]
        if bad:
            raise ValueError(f"diameters must be in [0.3, 6] m, got {bad}")
        return v

    @model_validator(mode="after")
    def _fits(self) -> StudyConfig:
        lo = min(self.diameters_m)
        bad = [h for h in self.sweep.mount_height_m if h >= lo]
        if bad:
            raise ValueError(
                f"sweep.mount_height_m {bad} must be below the smallest diameter ({lo} m)"
            )
        if self.water_depth_m >= 0.5 * lo:
            raise ValueError(f"water_depth_m must be below half the smallest diameter ({lo} m)")
        return self


def load_study_config(path: str | Path) -> StudyConfig:
    """Load a study file; ``ConfigError`` names the file and the bad key."""
    return load_model(Path(path), StudyConfig)


PAPER_DESIGN: dict[str, Any] = {
    "mount_height_m": 0.65,
    "mount_lateral_m": 0.0,
    "pan_limit_deg": 60.0,
    "tilt_limit_deg": 22.5,
    "lens": Lens(name="8 mm/3.45 um (paper)", focal_mm=8.0, pixel_um=3.45),
    "camera1_hfov_deg": 101.0,
    "settle_s": 5.0,
    "speed_m_s": 0.3,
}
