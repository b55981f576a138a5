"""The robot's rig: camera-1 fixed on the body, camera-2 on a pan-tilt gimbal, and the frames
that chain them into the culvert frame (paper III-B):

    T_S_C2(pan, tilt, x) = T_S_G(x) Rz(pan) Ry(tilt) T_G_C2

The CCF origin is the gimbal's rotation centre at mission start, and the robot moves only along
+x_S, so T_S_G(x) is a pure translation by x. Camera-1 is fixed to the body at ``t_G_C1``
(relative to the gimbal centre, body-aligned axes), optionally pitched down by ``pitch1_rad``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.transforms import R_OPTICAL_FROM_BODY, Ry, Rz, make_transform


@dataclass(frozen=True)
class Box3:
    """An axis-aligned box, ``lo`` and ``hi`` of shape (3,), in the frame its owner names."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def contains(self, p: ArrayLike) -> NDArray[np.bool_]:
        """Whether points (..., 3) lie inside the box."""
        q = np.asarray(p, dtype=np.float64)
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        return np.all((q >= lo) & (q <= hi), axis=-1)


@dataclass(frozen=True)
class Rig:
    """Cameras, mounts and limits of the inspection robot. SI units and radians."""

    camera1: PinholeCamera
    camera2: PinholeCamera
    t_G_C1: tuple[float, float, float] = (0.10, 0.0, -0.08)
    pitch1_rad: float = 0.0
    t_G_C2: tuple[float, float, float] = (0.06, 0.0, 0.0)
    pan_limits_rad: tuple[float, float] = (np.deg2rad(-60.0), np.deg2rad(60.0))
    tilt_limits_rad: tuple[float, float] = (np.deg2rad(-22.5), np.deg2rad(22.5))
    depth_range_m: tuple[float, float] = (0.3, 20.0)
    slew_rad_s: float = np.deg2rad(60.0)
    settle_s: float = 5.0
    base_speed_m_s: float = 0.3
    #: Camera-1's exposure with the flood light (None: not known, frames are taken standing)
    #: and the time its rolling shutter takes to read a frame out.
    camera1_exposure_s: float | None = None
    camera1_readout_s: float = 0.0
    #: The robot's own body as a box in the (non-rotating) gimbal base frame, for the planner's
    #: self-occlusion keep-out.
    body_keepout_G: Box3 = field(default_factory=lambda: Box3((-1.1, -0.3, -0.7), (0.0, 0.3, -0.1)))
    name: str = "rig"

    # -- frames ------------------------------------------------------------------------------
    def T_S_G(self, x: ArrayLike) -> NDArray[np.float64]:
        """Gimbal base to CCF at axial position(s) x (...): shape (..., 4, 4)."""
        x_ = np.asarray(x, dtype=np.float64)
        t = np.zeros((*x_.shape, 3))
        t[..., 0] = x_
        return make_transform(np.broadcast_to(np.eye(3), (*x_.shape, 3, 3)), t)

    @property
    def T_G_C2(self) -> NDArray[np.float64]:
        """Camera-2 (optical) to the gimbal's rotating head at pan = tilt = 0: shape (4, 4)."""
        return make_transform(R_OPTICAL_FROM_BODY, self.t_G_C2)

    def R_S_C2(self, pan: ArrayLike, tilt: ArrayLike) -> NDArray[np.float64]:
        """Rotation of camera-2 into the CCF, (..., 3, 3) for broadcast pan and tilt (rad)."""
        return Rz(pan) @ Ry(tilt) @ R_OPTICAL_FROM_BODY

    def T_S_C2(self, pan: ArrayLike, tilt: ArrayLike, x: ArrayLike) -> NDArray[np.float64]:
        """Camera-2 to CCF for broadcast pan, tilt (rad) and x (m): shape (..., 4, 4)."""
        pan_, tilt_, x_ = np.broadcast_arrays(
            np.asarray(pan, dtype=np.float64),
            np.asarray(tilt, dtype=np.float64),
            np.asarray(x, dtype=np.float64),
        )
        R_G = Rz(pan_) @ Ry(tilt_)  # gimbal head orientation in the gimbal base frame
        T_Gb_Gh = make_transform(R_G, np.zeros((*pan_.shape, 3)))
        return self.T_S_G(x_) @ T_Gb_Gh @ self.T_G_C2

    def camera2_centre_S(
        self, pan: ArrayLike, tilt: ArrayLike, x: ArrayLike
    ) -> NDArray[np.float64]:
        """Optical centre of camera-2 in the CCF, (..., 3). Cheaper than the full transform."""
        pan_, tilt_, x_ = np.broadcast_arrays(
            np.asarray(pan, dtype=np.float64),
            np.asarray(tilt, dtype=np.float64),
            np.asarray(x, dtype=np.float64),
        )
        c = (Rz(pan_) @ Ry(tilt_)) @ np.asarray(self.t_G_C2)
        c[..., 0] += x_
        return c

    def T_S_C1(self, x: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Camera-1 (optical) to CCF with the robot's gimbal centre at x (...): (..., 4, 4)."""
        x_ = np.asarray(x, dtype=np.float64)
        t = np.broadcast_to(np.asarray(self.t_G_C1, dtype=np.float64), (*x_.shape, 3)).copy()
        t[..., 0] += x_
        R = Ry(self.pitch1_rad) @ R_OPTICAL_FROM_BODY
        return make_transform(np.broadcast_to(R, (*x_.shape, 3, 3)), t)

    # -- limits ------------------------------------------------------------------------------
    def clamp_pan_tilt(self, pan: float, tilt: float) -> tuple[float, float]:
        """The (pan, tilt) actually commanded for a request: clamped into the gimbal limits."""
        return (
            float(np.clip(pan, *self.pan_limits_rad)),
            float(np.clip(tilt, *self.tilt_limits_rad)),
        )


#: Rig fields added after runs were first recorded: a mission.json without them is read with
#: these defaults (camera-1's exposure unknown: frames were taken standing).
RIG_FIELDS_ADDED: dict[str, object] = {"camera1_exposure_s": None, "camera1_readout_s": 0.0}


@dataclass(frozen=True)
class MotionCheck:
    """Whether camera-1 can take its frame while the base walks: the worst motion blur in the
    frame (px) and how far the robot moves while the frame is exposed and read out (m)."""

    ok: bool
    blur_px: float
    shift_m: float
    reason: str


def motion_check(
    rig: Rig,
    wall_radius_m: float,
    *,
    speed_m_s: float | None = None,
    max_blur_px: float = 1.0,
    max_shift_m: float = 0.01,
) -> MotionCheck:
    """Camera-1 on the move along +x inside a culvert of ``wall_radius_m``.

    Walking d = v T towards the scene during the exposure T moves a wall point at image radius
    r (px) and depth Z by r d / Z. The wall lies ``wall_radius_m`` off the axis, so r = f R / Z
    and the blur is r^2 d / (f R): worst at the image's corner, where the nearest wall shows.
    Stereo depth stays valid when both views blur by under ``max_blur_px`` (they are exposed
    together) and the robot moves under ``max_shift_m`` while the rolling shutter reads the
    frame out (rows taken from places that far apart no longer describe one section)."""
    if not wall_radius_m > 0:
        raise ValueError(f"wall_radius_m must be > 0, got {wall_radius_m}")
    v = rig.base_speed_m_s if speed_m_s is None else float(speed_m_s)
    T = rig.camera1_exposure_s
    if T is None:
        return MotionCheck(False, math.inf, math.inf, "camera-1 exposure unknown: frames stop")
    cam = rig.camera1
    r_px = math.hypot(max(cam.cx, cam.width - cam.cx), max(cam.cy, cam.height - cam.cy))
    blur = r_px**2 * v * T / (min(cam.fx, cam.fy) * wall_radius_m)
    shift = v * (T + rig.camera1_readout_s)
    if blur > max_blur_px:
        why = f"motion blur {blur:.2f} px > {max_blur_px:g} px at {v:g} m/s, {T * 1e3:g} ms"
        return MotionCheck(False, blur, shift, why + ": frames stop")
    if shift > max_shift_m:
        why = f"the robot moves {shift * 1e3:.1f} mm > {max_shift_m * 1e3:g} mm during the frame"
        return MotionCheck(False, blur, shift, why + ": frames stop")
    return MotionCheck(True, blur, shift, f"sharp on the move ({blur:.2f} px blur)")
