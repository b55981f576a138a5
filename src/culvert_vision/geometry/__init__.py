"""Frames, rig, pinhole cameras, the culvert cylinder (fit, clock positions, ray exits) and
wall patches (overlap and IoU, wrap at the crown). Plain numpy (SciPy's least squares for the
culvert fit, imported where it is used), no I/O; imports nothing else of ours.

Conventions (DESIGN.md, paper III-B): the culvert frame S has +x along the culvert, +z up and
+y left; ``T_A_B`` maps coordinates of frame B into frame A; points are arrays of shape (N, 3).
"""

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.checks import check_points, check_transform
from culvert_vision.geometry.culvert import (
    CulvertCircle,
    CulvertFit,
    CulvertFitError,
    clip_to_wall,
    clock_position,
    clock_to_angle,
    estimate_water_z,
    fit_culvert,
    format_clock,
    inward_normal,
    radial_offset,
    ray_exit_param,
    unroll,
    wall_angle,
    wall_point,
)
from culvert_vision.geometry.rig import Box3, Rig
from culvert_vision.geometry.transforms import (
    R_OPTICAL_FROM_BODY,
    Ry,
    Rz,
    apply_transform,
    invert_transform,
    make_transform,
    rotation_transform,
    translation,
)
from culvert_vision.geometry.wallpatch import WallPatch, arc_overlap, patch_iou, patch_overlap

__all__ = [
    "R_OPTICAL_FROM_BODY",
    "Box3",
    "CulvertCircle",
    "CulvertFit",
    "CulvertFitError",
    "PinholeCamera",
    "Rig",
    "Ry",
    "Rz",
    "WallPatch",
    "apply_transform",
    "arc_overlap",
    "check_points",
    "check_transform",
    "clip_to_wall",
    "clock_position",
    "clock_to_angle",
    "estimate_water_z",
    "fit_culvert",
    "format_clock",
    "invert_transform",
    "inward_normal",
    "make_transform",
    "patch_iou",
    "patch_overlap",
    "radial_offset",
    "ray_exit_param",
    "rotation_transform",
    "translation",
    "unroll",
    "wall_angle",
    "wall_point",
]
