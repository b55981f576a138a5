"""Images for VLMs: the resize a model's processor would apply (done on the client, so the
pixel frame of pixel-coordinate answers is known) and base64 data URLs."""

from __future__ import annotations

import base64
import io
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

# Qwen2.5-VL's image processor defaults (patch 14 x merge 2 = 28 px per token side).
QWEN_FACTOR = 28
QWEN_MIN_PIXELS = 56 * 56
QWEN_MAX_PIXELS = 28 * 28 * 1280


def smart_resize(
    height: int,
    width: int,
    factor: int = QWEN_FACTOR,
    min_pixels: int = QWEN_MIN_PIXELS,
    max_pixels: int = QWEN_MAX_PIXELS,
) -> tuple[int, int]:
    """(height, width) the Qwen2.5-VL processor resizes an image to: both sides multiples of
    ``factor``, the area within [min_pixels, max_pixels], the aspect ratio kept as far as
    possible (the algorithm of ``qwen_vl_utils.smart_resize``). Send an image of exactly this
    size and the processor leaves it alone, so ``bbox_2d`` pixels refer to the image sent."""
    if height <= 0 or width <= 0:
        raise ValueError(f"image size must be positive, got {width} x {height}")
    if max(height, width) / min(height, width) > 200:
        raise ValueError(f"aspect ratio of {width} x {height} exceeds 200, which Qwen-VL refuses")
    h_bar = max(factor, round(height / factor) * factor)
    w_bar = max(factor, round(width / factor) * factor)
    if h_bar * w_bar > max_pixels:
        beta = math.sqrt((height * width) / max_pixels)
        h_bar = max(factor, math.floor(height / beta / factor) * factor)
        w_bar = max(factor, math.floor(width / beta / factor) * factor)
    elif h_bar * w_bar < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h_bar = math.ceil(height * beta / factor) * factor
        w_bar = math.ceil(width * beta / factor) * factor
    return h_bar, w_bar


def resize_rgb(rgb: NDArray[np.uint8], width: int, height: int) -> NDArray[np.uint8]:
    """RGB (H, W, 3) uint8 resized to (height, width, 3) (Lanczos for downscaling)."""
    from PIL import Image

    img = np.ascontiguousarray(np.asarray(rgb)[..., :3])
    if img.shape[1] == width and img.shape[0] == height:
        return img
    return np.asarray(Image.fromarray(img).resize((width, height), Image.Resampling.LANCZOS))


def prepare_image(
    rgb: NDArray[np.uint8], *, qwen_resize: bool = False, max_side: int | None = 2048
) -> tuple[NDArray[np.uint8], dict[str, Any]]:
    """The image to send and what was done to it: ``meta["sent_size"] = [w, h]``.

    ``qwen_resize``: to the Qwen2.5-VL processor's size (:func:`smart_resize`); otherwise only
    shrunk, aspect kept, when a side exceeds ``max_side``.
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
    H, W = img.shape[:2]
    if qwen_resize:
        h, w = smart_resize(H, W)
        how = "qwen2.5 smart_resize"
    elif max_side and max(H, W) > max_side:
        s = max_side / max(H, W)
        w, h = max(1, round(W * s)), max(1, round(H * s))
        how = f"shrunk to a {max_side} px side"
    else:
        w, h, how = W, H, "as captured"
    return resize_rgb(img, w, h), {"original_size": [W, H], "sent_size": [w, h], "resize": how}


def data_url(rgb: NDArray[np.uint8], *, fmt: str = "JPEG", quality: int = 90) -> str:
    """``data:image/jpeg;base64,...`` (or PNG) of an RGB image."""
    from PIL import Image

    buf = io.BytesIO()
    im = Image.fromarray(np.ascontiguousarray(np.asarray(rgb)[..., :3]))
    if fmt.upper() == "PNG":
        im.save(buf, format="PNG")
        mime = "image/png"
    else:
        im.save(buf, format="JPEG", quality=quality)
        mime = "image/jpeg"
    return f"data:{mime};base64,{base64.b64encode(buf.getvalue()).decode('ascii')}"


__all__ = ["data_url", "prepare_image", "resize_rgb", "smart_resize"]
