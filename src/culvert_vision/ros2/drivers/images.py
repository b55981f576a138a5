"""Pure conversions for the vendors' camera drivers: their image encodings to our arrays, Bayer
demosaicing, depth in metres, and the intrinsics check against the rig. numpy only (no ROS), so
they are tested without a graph.

Arrays: colour (H, W, 3) uint8 RGB; depth (H, W) float32 metres with NaN where unknown;
raw Bayer (H, W) uint8 or uint16 in the sensor's pattern.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.camera import PinholeCamera

#: encoding -> (dtype, channels) of what the drivers publish: the ZED wrapper's ``bgra8`` colour
#: and ``32FC1``/``16UC1`` depth, the Spinnaker driver's ``bgr8``/``rgb8``/``mono8``/Bayer.
RAW_ENCODINGS: dict[str, tuple[np.dtype[Any], int]] = {
    "rgb8": (np.dtype(np.uint8), 3),
    "bgr8": (np.dtype(np.uint8), 3),
    "rgba8": (np.dtype(np.uint8), 4),
    "bgra8": (np.dtype(np.uint8), 4),
    "mono8": (np.dtype(np.uint8), 1),
    "mono16": (np.dtype(np.uint16), 1),
    "32FC1": (np.dtype(np.float32), 1),
    "16UC1": (np.dtype(np.uint16), 1),
    "16SC1": (np.dtype(np.int16), 1),
    **{f"bayer_{p}8": (np.dtype(np.uint8), 1) for p in ("rggb", "bggr", "gbrg", "grbg")},
    **{f"bayer_{p}16": (np.dtype(np.uint16), 1) for p in ("rggb", "bggr", "gbrg", "grbg")},
}

COLOUR_ENCODINGS = (
    "rgb8",
    "bgr8",
    "rgba8",
    "bgra8",
    "mono8",
    "mono16",
    *(e for e in RAW_ENCODINGS if e.startswith("bayer_")),
)
DEPTH_ENCODINGS = ("32FC1", "16UC1")


def raw_array(
    data: bytes, width: int, height: int, step: int, encoding: str, bigendian: bool = False
) -> NDArray[Any]:
    """The pixels of a ``sensor_msgs/Image`` as (H, W) or (H, W, C) of the encoding's dtype.
    Rows may be padded (``step`` > width * pixel size)."""
    if encoding not in RAW_ENCODINGS:
        raise ValueError(
            f"unsupported image encoding {encoding!r}; the drivers' encodings handled are "
            f"{sorted(RAW_ENCODINGS)}"
        )
    dtype, channels = RAW_ENCODINGS[encoding]
    row = width * channels * dtype.itemsize
    buf = np.frombuffer(data, dtype=np.uint8)
    if step < row or buf.size < step * height:
        raise ValueError(
            f"{encoding} image data too short: {buf.size} bytes for {height} rows of step {step} "
            f"(a {width}-pixel row needs {row})"
        )
    rows = buf[: step * height].reshape(height, step)[:, :row]
    dt = dtype.newbyteorder(">" if bigendian else "<")
    a = np.ascontiguousarray(rows).view(dt).astype(dtype, copy=False)
    shape = (height, width) if channels == 1 else (height, width, channels)
    return a.reshape(shape).copy()


def demosaic(raw: NDArray[Any], pattern: str) -> NDArray[np.uint8]:
    """Bilinear demosaicing of a Bayer image (H, W) in ``pattern`` (rggb, bggr, gbrg, grbg:
    the 2x2 tile read row by row) to RGB (H, W, 3) uint8 (16-bit input is scaled down)."""
    if pattern not in ("rggb", "bggr", "gbrg", "grbg"):
        raise ValueError(f"unknown Bayer pattern {pattern!r}")
    a = np.asarray(raw)
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] < 2:
        raise ValueError(f"a Bayer image is (H, W) with H, W >= 2, got shape {a.shape}")
    scale = 255.0 / 65535.0 if a.dtype == np.uint16 else 1.0
    f = a.astype(np.float64) * scale
    h, w = f.shape
    masks = {c: np.zeros((h, w), dtype=bool) for c in "rgb"}
    for i, c in enumerate(pattern):
        masks[c][i // 2 :: 2, i % 2 :: 2] = True
    out = np.empty((h, w, 3), dtype=np.float64)
    for k, c in enumerate("rgb"):
        m = masks[c].astype(np.float64)
        # Normalised 3x3 convolution: the mean of this colour's samples in each neighbourhood
        # (bilinear interpolation for a Bayer lattice), measured samples kept as they are.
        num = _box3(f * m)
        den = _box3(m)
        est = num / np.maximum(den, 1e-12)
        out[..., k] = np.where(masks[c], f, est)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _box3(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """3x3 weighted sum (centre 4, edges 2, corners 1) with edge replication."""
    p = np.pad(a, 1, mode="edge")
    k = np.array([1.0, 2.0, 1.0])
    rows = k[0] * p[:-2] + k[1] * p[1:-1] + k[2] * p[2:]
    return k[0] * rows[:, :-2] + k[1] * rows[:, 1:-1] + k[2] * rows[:, 2:]


def mosaic(rgb: NDArray[np.uint8], pattern: str) -> NDArray[np.uint8]:
    """The Bayer image (H, W) a sensor with ``pattern`` records of RGB (H, W, 3) (the
    simulator's camera-2; the inverse of :func:`demosaic` at the sampled pixels)."""
    if pattern not in ("rggb", "bggr", "gbrg", "grbg"):
        raise ValueError(f"unknown Bayer pattern {pattern!r}")
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"RGB must be (H, W, 3), got shape {a.shape}")
    out = np.empty(a.shape[:2], dtype=a.dtype)
    for i, c in enumerate(pattern):
        out[i // 2 :: 2, i % 2 :: 2] = a[i // 2 :: 2, i % 2 :: 2, "rgb".index(c)]
    return out


def to_rgb(pixels: NDArray[Any], encoding: str) -> NDArray[np.uint8]:
    """A colour image of a driver's ``encoding`` as RGB (H, W, 3) uint8: alpha dropped, BGR
    swapped, mono repeated, Bayer demosaiced."""
    if encoding not in COLOUR_ENCODINGS:
        raise ValueError(
            f"{encoding!r} is not a colour encoding; expected one of {list(COLOUR_ENCODINGS)}"
        )
    a = np.asarray(pixels)
    if encoding.startswith("bayer_"):
        return demosaic(a, encoding[len("bayer_") :].rstrip("0123456789"))
    if encoding in ("mono8", "mono16"):
        g = a if encoding == "mono8" else (a.astype(np.uint32) * 255 // 65535).astype(np.uint8)
        return np.repeat(g[..., None], 3, axis=2).astype(np.uint8)
    rgb = a[..., :3]
    if encoding.startswith("bgr"):
        rgb = rgb[..., ::-1]
    return np.ascontiguousarray(rgb, dtype=np.uint8)


def depth_metres(pixels: NDArray[Any], encoding: str) -> NDArray[np.float32]:
    """Depth of a driver's ``encoding`` as float32 metres (H, W), NaN where unknown:
    ``32FC1`` metres (the ZED's NaN/+-inf kept unknown), ``16UC1`` millimetres (0 = unknown,
    the ZED's ``openni_depth_mode``)."""
    a = np.asarray(pixels)
    if encoding == "32FC1":
        d = a.astype(np.float32, copy=True)
        d[~np.isfinite(d) | (d <= 0)] = np.nan
        return d
    if encoding == "16UC1":
        d = a.astype(np.float32) * np.float32(1e-3)
        d[a == 0] = np.nan
        return d
    raise ValueError(f"{encoding!r} is not a depth encoding; expected one of {DEPTH_ENCODINGS}")


@dataclass(frozen=True)
class IntrinsicsCheck:
    """How a driver's intrinsics compare with the rig's: the largest relative difference of
    fx, fy, cx, cy (the rig scaled to the driver's resolution) and what differs."""

    max_rel_diff: float
    resolution_differs: bool
    message: str

    def disagrees(self, tolerance: float) -> bool:
        """Over ``tolerance`` (relative) in any of fx, fy, cx, cy; another resolution of the
        same camera (the ZED at HD720, the rig at HD2K) agrees once scaled."""
        return self.max_rel_diff > tolerance


def compare_intrinsics(driver: PinholeCamera, rig: PinholeCamera) -> IntrinsicsCheck:
    """Compare the driver's camera_info with the rig's intrinsics (pure)."""
    ref = rig
    res = (driver.width, driver.height) != (rig.width, rig.height)
    if res:
        ref = rig.scaled(driver.width, driver.height)
    pairs = {"fx": (driver.fx, ref.fx), "fy": (driver.fy, ref.fy)}
    pairs |= {"cx": (driver.cx, ref.cx), "cy": (driver.cy, ref.cy)}
    rel = {k: abs(a - b) / max(abs(b), 1e-9) for k, (a, b) in pairs.items()}
    worst = max(rel, key=lambda k: rel[k])
    parts = []
    if res:
        parts.append(
            f"resolution {driver.width}x{driver.height} vs the rig's {rig.width}x{rig.height}"
        )
    parts.append(
        f"{worst} {pairs[worst][0]:.2f} vs the rig's {pairs[worst][1]:.2f} "
        f"({100 * rel[worst]:.1f} %)"
    )
    return IntrinsicsCheck(float(rel[worst]), res, "; ".join(parts))
