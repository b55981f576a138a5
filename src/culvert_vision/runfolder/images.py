"""The image files of a run folder: 8-bit RGB PNGs, depth as 16-bit PNGs in millimetres, and
the simulator's per-image ground truth as pickle-free ``.npz``."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.runfolder.codec import encode


def png_bytes(rgb: NDArray[np.uint8], *, compress_level: int = 1) -> bytes:
    """An RGB image (H, W, 3) uint8 as PNG bytes."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(
        buf, format="PNG", compress_level=compress_level
    )
    return buf.getvalue()


def read_png(path: Path) -> NDArray[np.uint8]:
    """A PNG as RGB (H, W, 3) uint8."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


def depth_png_bytes(depth: NDArray[np.floating]) -> bytes:
    """Depth (H, W) metres as a 16-bit PNG in millimetres (0 = no depth), lossless to 1 mm."""
    from PIL import Image

    d = np.asarray(depth, dtype=np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.clip(np.round(d * 1000.0), 0, 65535), 0).astype(
        np.uint16
    )
    buf = io.BytesIO()
    Image.fromarray(mm).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def decode_depth_png(data: bytes) -> NDArray[np.float32]:
    """Inverse of :func:`depth_png_bytes`: metres (H, W), NaN where there was no depth."""
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        mm = np.asarray(im, dtype=np.float64)
    d = mm / 1000.0
    d[mm == 0] = np.nan
    return d.astype(np.float32)


def read_depth_png(path: Path) -> NDArray[np.float32]:
    return decode_depth_png(path.read_bytes())


def truth_bytes(truth: dict[str, Any]) -> bytes:
    """Simulator ground truth as a compressed .npz: numeric arrays as arrays, everything else
    (ids, counts, names) as one JSON document, so it loads without pickle."""
    arrays: dict[str, Any] = {}
    other: dict[str, Any] = {}
    for k, v in truth.items():
        if isinstance(v, np.ndarray) and v.dtype != object:
            arrays[k] = v
        else:
            other[k] = v
    arrays["__json__"] = np.frombuffer(json.dumps(encode(other)).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def read_truth(path: Path) -> dict[str, Any]:
    """Inverse of :func:`truth_bytes`."""
    with np.load(path, allow_pickle=False) as z:
        out: dict[str, Any] = {k: z[k] for k in z.files if k != "__json__"}
        if "__json__" in z.files:
            out.update(json.loads(bytes(z["__json__"]).decode()))
    return out
