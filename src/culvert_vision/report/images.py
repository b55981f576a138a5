"""Images for the self-contained report: boxes drawn into a copy of the frame, downscaling,
and base64 data URLs (JPEG) so the HTML file needs nothing else."""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont, ImageOps

FRAME_MAX_PX = 960
FRAME_JPEG_QUALITY = 75
CLOSEUP_MAX_PX = 1200
# Noisy low-light images: higher JPEG qualities nearly double the size for little gain.
CLOSEUP_JPEG_QUALITY = 72

#: Box colours by assessment label (RGB), shared with the wall map.
LABEL_RGB: dict[str | None, tuple[int, int, int]] = {
    "Confirmed": (200, 40, 40),
    "Partially Confirmed": (230, 140, 20),
    "Not Confirmed": (120, 130, 140),
    None: (40, 110, 200),
}


def label_hex(label: str | None) -> str:
    r, g, b = LABEL_RGB.get(label, LABEL_RGB[None])
    return f"#{r:02x}{g:02x}{b:02x}"


def load_rgb(path: Path) -> Image.Image:
    """Open an image as RGB (16-bit and palette PNGs included), honouring EXIF rotation."""
    with Image.open(path) as src:
        src.load()
        im: Image.Image = ImageOps.exif_transpose(src)
        if im.mode in ("I;16", "I;16B", "I"):
            im = im.point(lambda v: v / 256).convert("L")
        return im.convert("RGB")


def downscale(img: Image.Image, max_px: int) -> Image.Image:
    """Shrink so the longer side is at most ``max_px`` (never enlarges)."""
    w, h = img.size
    s = max_px / max(w, h)
    if s >= 1.0:
        return img
    return img.resize((max(1, round(w * s)), max(1, round(h * s))), Image.Resampling.LANCZOS)


def draw_boxes(
    img: Image.Image,
    boxes01: Sequence[tuple[Sequence[float], str, tuple[int, int, int], bool]],
) -> Image.Image:
    """A copy of ``img`` with boxes drawn: (box [x0,y0,x1,y1] in 0-1, tag, colour, emphasised).
    Emphasised boxes are thick with a filled tag; others thin, so the finding stands out among
    its neighbours in the same frame."""
    out = img.copy()
    d = ImageDraw.Draw(out)
    w, h = out.size
    base = max(2, round(max(w, h) / 320))
    try:
        font = ImageFont.load_default(size=max(12, round(h / 28)))
    except TypeError:  # Pillow < 10.1 has no sized default font
        font = ImageFont.load_default()
    for box, tag, rgb, strong in sorted(boxes01, key=lambda b: b[3]):
        x0, y0, x1, y1 = box[0] * w, box[1] * h, box[2] * w, box[3] * h
        lw = base * 2 if strong else base
        if strong:  # dark halo keeps the box visible on bright and dark walls alike
            d.rectangle([x0 - lw, y0 - lw, x1 + lw, y1 + lw], outline=(0, 0, 0), width=lw)
        d.rectangle([x0, y0, x1, y1], outline=rgb if strong else (235, 235, 235), width=lw)
        if tag:
            tb = d.textbbox((0, 0), tag, font=font)
            tw, th = tb[2] - tb[0], tb[3] - tb[1]
            ty = y0 - th - 2 * base - lw if y0 - th - 2 * base - lw > 0 else y1 + lw
            tx = min(max(x0, 0), max(w - tw - 2 * base, 0))
            fill = rgb if strong else (60, 60, 60)
            d.rectangle([tx, ty, tx + tw + 2 * base, ty + th + 2 * base], fill=fill)
            d.text((tx + base - tb[0], ty + base - tb[1]), tag, fill=(255, 255, 255), font=font)
    return out


def data_url(img: Image.Image, quality: int = 80) -> str:
    """JPEG data URL of an image."""
    buf = io.BytesIO()
    img.convert("RGB").save(buf, format="JPEG", quality=quality, optimize=True, progressive=True)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
