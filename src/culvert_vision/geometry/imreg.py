"""Image registration of two close-ups from one viewpoint (pure numpy): the translation
between them by phase correlation on the wall's texture, and how well the aligned pair
correlates. A revisit checks a known defect with it (``mission.revisit``) and measures its
change on the aligned pair (``condition.change``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def align_closeups(
    before: NDArray[Any], after: NDArray[Any], size: int = 128
) -> tuple[float, float, float]:
    """Translation (du, dv) in pixels of ``after`` against ``before`` (both (H, W, 3) or (H, W),
    same size) by phase correlation on the wall's texture, and the correlation of the aligned
    images in [-1, 1]: (du, dv, score). A feature at (u, v) in before is at (u + du, v + dv)."""
    a, b = _grey(before), _grey(after)
    if a.shape != b.shape:
        raise ValueError(f"close-ups must have one size, got {a.shape} and {b.shape}")
    f = max(1, round(max(a.shape) / size))
    a, b = _block(a, f), _block(b, f)
    a, b = _hp(a), _hp(b)
    win = np.outer(np.hanning(a.shape[0]), np.hanning(a.shape[1]))
    Fa, Fb = np.fft.fft2(a * win), np.fft.fft2(b * win)
    R = Fb * np.conj(Fa)
    R /= np.maximum(np.abs(R), 1e-12)
    r = np.real(np.fft.ifft2(R))
    iy, ix = np.unravel_index(int(np.argmax(r)), r.shape)
    dy = iy - r.shape[0] if iy > r.shape[0] // 2 else iy
    dx = ix - r.shape[1] if ix > r.shape[1] // 2 else ix
    score = _overlap_corr(a, b, int(dx), int(dy))
    return float(dx * f), float(dy * f), score


def _grey(img: NDArray[Any]) -> F64:
    g = np.asarray(img, dtype=np.float64)
    return g.mean(axis=2) if g.ndim == 3 else g


def _block(a: F64, f: int) -> F64:
    h, w = (a.shape[0] // f) * f, (a.shape[1] // f) * f
    return a[:h, :w].reshape(h // f, f, w // f, f).mean(axis=(1, 3))


def _hp(a: F64) -> F64:
    """Log brightness minus its blurred self: texture, not the light's fall-off."""
    la = np.log(a + 1.0)
    k = max(3, min(a.shape) // 4)  # the wall's blotches, not the sensor's noise
    pad = np.pad(la, k, mode="edge")
    c = np.cumsum(np.cumsum(pad, 0), 1)
    c = np.pad(c, ((1, 0), (1, 0)))
    h, w = la.shape
    s = c[2 * k + 1 : 2 * k + 1 + h, 2 * k + 1 : 2 * k + 1 + w] - c[:h, 2 * k + 1 : 2 * k + 1 + w]
    s = s - c[2 * k + 1 : 2 * k + 1 + h, :w] + c[:h, :w]
    return la - s / (2 * k + 1) ** 2


def _overlap_corr(a: F64, b: F64, dx: int, dy: int) -> float:
    """Correlation of the overlap of ``a`` and ``b`` moved by (dx, dy), on its outer ring:
    the middle, where the known defect is framed and may have changed, does not count."""
    h, w = a.shape
    if abs(dx) >= w // 2 or abs(dy) >= h // 2:
        return 0.0
    A = a[max(0, -dy) : h - max(0, dy), max(0, -dx) : w - max(0, dx)]
    B = b[max(0, dy) : h - max(0, -dy), max(0, dx) : w - max(0, -dx)]
    ring = np.ones(A.shape, bool)
    hh, ww = A.shape
    ring[hh // 4 : hh - hh // 4, ww // 4 : ww - ww // 4] = False
    A, B = A[ring], B[ring]
    A, B = A - A.mean(), B - B.mean()
    den = math.sqrt(float((A * A).sum() * (B * B).sum()))
    return float((A * B).sum() / den) if den > 0 else 0.0
