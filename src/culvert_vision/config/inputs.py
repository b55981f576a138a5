"""The one boundary for what a user hands a command: files, images, numbers and output paths.

Each check raises :class:`~culvert_vision.errors.InputError` (exit code 2) with one line that
names the input (its flag or path) and what to give instead, before anything is written or the
robot moves. The CLI modules and the launch options (``app.launch``) call these instead of
checking values their own way; YAML goes through :func:`culvert_vision.config.loader.read_yaml`,
which reads text with :func:`read_text` too.
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.errors import InputError, UserError

#: Pixels above which an image is refused unread (a decompression bomb: a small file whose
#: header claims a huge image). 64 MP is over any camera on the robot (camera-2: 20 MP).
MAX_IMAGE_PIXELS = 64_000_000


def _exists(path: Path, what: str, error: type[UserError]) -> None:
    if not path.exists():
        raise error(f"{what} {path}: no such file")
    if path.is_dir():
        raise error(f"{what} {path} is a folder: give a file")


def read_text(
    path: str | Path, what: str = "file", error: type[UserError] = InputError, kind: str = ""
) -> str:
    """A text file's contents (UTF-8); a missing file, a folder or binary content is
    ``error`` naming ``what`` (the flag or the kind of file) and the path; ``kind`` (YAML,
    JSON) says what to give instead."""
    p = Path(path)
    _exists(p, what, error)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise error(f"{what} {p}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = None
    if text is None or "\x00" in text:
        raise error(f"{what} {p} is a binary file, not text: give a {kind or 'text'} file")
    return text


def read_json(path: str | Path, what: str = "file") -> Any:
    """A JSON file, parsed; errors as :func:`read_text`, and bad JSON names line and column."""
    p = Path(path)
    try:
        return json.loads(read_text(p, what, kind="JSON"))
    except json.JSONDecodeError as exc:
        raise InputError(
            f"{what} {p}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None


def load_npy(path: str | Path, what: str = "file") -> np.ndarray:
    """A ``.npy`` array (no pickles); a file that is no NumPy array is refused by name."""
    p = Path(path)
    _exists(p, what, InputError)
    try:
        arr: np.ndarray = np.load(p, allow_pickle=False)
    except (ValueError, OSError, EOFError):
        raise InputError(
            f"{what} {p} is not a NumPy .npy array (no .npy header, or cut short); save it "
            "with numpy.save, or give a .csv"
        ) from None
    if not isinstance(arr, np.ndarray):
        raise InputError(f"{what} {p} holds several arrays (.npz); give one .npy array")
    return arr


# -- images -------------------------------------------------------------------------------------
def _rgb_of(im: Any) -> np.ndarray:
    """RGB uint8 (H, W, 3) of an opened image: 16-bit and 32-bit integer images are scaled to
    8 bits (not clipped: a 16-bit frame keeps its contrast), palette, grey, CMYK and alpha are
    converted."""
    if im.mode in ("I;16", "I;16L", "I;16B", "I;16N", "I"):
        a = np.asarray(im).astype(np.int64)
        # 16-bit levels to 8-bit (65535 -> 255); a 32-bit image holding 8-bit levels as is
        g = a if im.mode == "I" and a.max(initial=0) <= 255 else a >> 8
        g8 = np.clip(g, 0, 255).astype(np.uint8)
        return np.repeat(g8[..., None], 3, axis=2)
    if im.mode == "F":
        a = np.asarray(im, dtype=np.float64)
        hi = float(np.nanmax(a)) if a.size else 0.0
        scale = 255.0 if hi <= 1.0 else 255.0 / hi
        g8 = np.clip(np.nan_to_num(a) * scale, 0, 255).astype(np.uint8)
        return np.repeat(g8[..., None], 3, axis=2)
    return np.asarray(im.convert("RGB"))


def load_rgb(path: str | Path, what: str = "image") -> np.ndarray:
    """An image file as RGB uint8 (H, W, 3), refused by name where it is no image, is cut
    short, or claims more than :data:`MAX_IMAGE_PIXELS` (a decompression bomb)."""
    import warnings

    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    _exists(p, what, InputError)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(p) as im:
                w, h = im.size
                if w * h > MAX_IMAGE_PIXELS:
                    raise InputError(
                        f"{what} {p} claims {w} x {h} pixels, over the limit of "
                        f"{MAX_IMAGE_PIXELS // 1_000_000} MP (a damaged or hostile file); give "
                        "a camera image"
                    )
                im.load()
                return _rgb_of(im)
    except InputError:
        raise
    except UnidentifiedImageError:
        raise InputError(f"{what} {p}: not an image file PIL can read (use PNG or JPEG)") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise InputError(f"{what} {p}: refused as a decompression bomb ({exc})") from None
    except (OSError, SyntaxError, ValueError) as exc:  # truncated, corrupt chunks
        raise InputError(
            f"{what} {p} cannot be decoded ({exc}): the file is cut short or damaged; copy it again"
        ) from None


# -- numbers and names --------------------------------------------------------------------------
def check_number(
    value: float | None,
    flag: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
    unit: str = "",
    why_max: str = "",
) -> float | None:
    """``value`` (None passes) as a finite float within bounds, else an ``InputError`` naming
    ``flag``. ``positive``: strictly above 0; ``why_max`` says where the maximum comes from."""
    if value is None:
        return None
    u = f" ({unit})" if unit else ""
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{flag} {value}: give a finite number{u}")
    if positive and v <= 0:
        raise InputError(f"{flag} {value:g}: give a positive number{u}")
    if minimum is not None and v < minimum:
        raise InputError(f"{flag} {value:g}: give at least {minimum:g}{u}")
    if maximum is not None and v > maximum:
        raise InputError(f"{flag} {value:g}: give at most {maximum:g}{u}{why_max}")
    return v


def check_choice(value: str, flag: str, choices: Iterable[str]) -> str:
    """``value`` if it is one of ``choices``; else an ``InputError`` with the closest and all."""
    options = list(choices)
    if value in options:
        return value
    hint = difflib.get_close_matches(value, options, n=1)
    dym = f" (did you mean '{hint[0]}'?)" if hint else ""
    raise InputError(f"{flag} {value!r} is not one of {', '.join(options)}{dym}")


# -- output paths -------------------------------------------------------------------------------
def check_output_file(path: str | Path, flag: str) -> Path:
    """A file to write: its folder must exist and it must not be a folder."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{flag} {p} is a folder: give a file name inside it")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        what = "is a file" if parent.exists() else "does not exist"
        raise InputError(f"{flag} {p}: its folder {parent} {what}; create it or pick another")
    return p


def check_output_dir(path: str | Path, flag: str) -> Path:
    """A folder to write into (created when missing): it must not be a file, nor lie under one."""
    p = Path(path)
    for q in (p, *p.parents):
        if q.exists() and not q.is_dir():
            raise InputError(f"{flag} {p}: {q} is a file, not a folder; give a folder")
        if q.is_dir():
            break
    return p


__all__ = [
    "MAX_IMAGE_PIXELS",
    "check_choice",
    "check_number",
    "check_output_dir",
    "check_output_file",
    "load_npy",
    "load_rgb",
    "read_json",
    "read_text",
]
