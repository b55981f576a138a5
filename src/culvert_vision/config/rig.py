"""Rig configuration (YAML) and its conversion to :class:`culvert_vision.geometry.Rig`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from culvert_vision.config.loader import load_model, packaged_config_path
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Box3, Rig

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CameraConfig(_Strict):
    model: str = ""
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    position_m: Vec3 = (0.0, 0.0, 0.0)
    pitch_deg: float = Field(default=0.0, ge=-90, le=90)
    depth_min_m: float = Field(default=0.3, gt=0)
    depth_max_m: float = Field(default=20.0, gt=0)
    #: exposure with the flood light and rolling-shutter readout (camera-1: frames on the move)
    exposure_ms: float | None = Field(default=None, gt=0)
    readout_ms: float = Field(default=0.0, ge=0)

    def camera(self) -> PinholeCamera:
        return PinholeCamera(self.width, self.height, self.fx, self.fy, self.cx, self.cy)


def _check_limits(lim: tuple[float, float], name: str) -> None:
    if not lim[0] < lim[1]:
        raise ValueError(f"{name} must be [min, max] with min < max, got {list(lim)}")


class GimbalConfig(_Strict):
    pan_limits_deg: tuple[float, float] = (-60.0, 60.0)
    tilt_limits_deg: tuple[float, float] = (-22.5, 22.5)
    slew_deg_s: float = Field(default=60.0, gt=0)
    settle_s: float = Field(default=5.0, ge=0)

    @model_validator(mode="after")
    def _limits(self) -> GimbalConfig:
        _check_limits(self.pan_limits_deg, "pan_limits_deg")
        _check_limits(self.tilt_limits_deg, "tilt_limits_deg")
        return self


class BaseConfig(_Strict):
    axial_speed_m_s: float = Field(default=0.3, gt=0)


class KeepoutConfig(_Strict):
    min_m: Vec3
    max_m: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> KeepoutConfig:
        if not all(a < b for a, b in zip(self.min_m, self.max_m, strict=True)):
            raise ValueError(
                f"min_m must be below max_m on every axis: {self.min_m} vs {self.max_m}"
            )
        return self


class RigConfig(_Strict):
    """The robot's cameras, gimbal, base and body keep-out."""

    name: str = "rig"
    camera1: CameraConfig
    camera2: CameraConfig
    gimbal: GimbalConfig = GimbalConfig()
    base: BaseConfig = BaseConfig()
    body_keepout: KeepoutConfig = KeepoutConfig(min_m=(-1.1, -0.3, -0.7), max_m=(0.0, 0.3, -0.1))

    def to_rig(self) -> Rig:
        g = self.gimbal
        return Rig(
            camera1=self.camera1.camera(),
            camera2=self.camera2.camera(),
            t_G_C1=self.camera1.position_m,
            pitch1_rad=float(np.deg2rad(self.camera1.pitch_deg)),
            t_G_C2=self.camera2.position_m,
            pan_limits_rad=(
                float(np.deg2rad(g.pan_limits_deg[0])),
                float(np.deg2rad(g.pan_limits_deg[1])),
            ),
            tilt_limits_rad=(
                float(np.deg2rad(g.tilt_limits_deg[0])),
                float(np.deg2rad(g.tilt_limits_deg[1])),
            ),
            depth_range_m=(self.camera1.depth_min_m, self.camera1.depth_max_m),
            slew_rad_s=float(np.deg2rad(g.slew_deg_s)),
            settle_s=g.settle_s,
            base_speed_m_s=self.base.axial_speed_m_s,
            camera1_exposure_s=None
            if self.camera1.exposure_ms is None
            else self.camera1.exposure_ms / 1000.0,
            camera1_readout_s=self.camera1.readout_ms / 1000.0,
            body_keepout_G=Box3(self.body_keepout.min_m, self.body_keepout.max_m),
            name=self.name,
        )


def default_rig_path() -> Path:
    return packaged_config_path("rig", "spot-zed2i-blackfly.yaml")


def load_rig(path: str | Path | None = None) -> Rig:
    """Load a rig file (default: the shipped Spot + ZED 2i + Blackfly rig)."""
    return load_model(path or default_rig_path(), RigConfig).to_rig()
