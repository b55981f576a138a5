"""Validating ``check_*`` functions for array boundaries: they raise ``ValueError`` naming the
actual shape, so a wrong array is caught where it enters, not three calls deeper."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def check_points(p: ArrayLike, name: str = "points", *, finite: bool = True) -> NDArray[np.float64]:
    """Return ``p`` as a float array of shape (N, 3); a single point (3,) becomes (1, 3).

    Raises ``ValueError`` with the actual shape, or where a value is NaN/inf if ``finite``.
    """
    a = np.asarray(p, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == 3:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a).all(axis=1)))
        raise ValueError(f"{name} holds {bad} non-finite row(s); drop NaN/inf points first")
    return a


def check_transform(T: ArrayLike, name: str = "T", *, batch: bool = True) -> NDArray[np.float64]:
    """Return ``T`` as a float array of shape (..., 4, 4) with a rigid rotation block.

    With ``batch=False`` only a single (4, 4) transform is accepted.
    """
    a = np.asarray(T, dtype=np.float64)
    if a.shape[-2:] != (4, 4) or (not batch and a.ndim != 2):
        want = "(..., 4, 4)" if batch else "(4, 4)"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or inf")
    R = a[..., :3, :3]
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max()
    if err > 1e-6:
        raise ValueError(f"{name} has a non-orthonormal rotation block (max error {err:.2e})")
    if np.abs(a[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 1e-9:
        raise ValueError(f"{name} must have last row [0, 0, 0, 1], got {a[..., 3, :].tolist()}")
    return a


def check_image(img: Any, name: str = "image", *, channels: int | None = None) -> NDArray[Any]:
    """Return ``img`` as an array of shape (H, W) or (H, W, C); ``channels`` fixes C."""
    a = np.asarray(img)
    if channels is None:
        ok = a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3, 4))
    elif channels == 1:
        ok = a.ndim == 2
    else:
        ok = a.ndim == 3 and a.shape[2] == channels
    if not ok or a.shape[0] == 0 or a.shape[1] == 0:
        want = "(H, W)" if channels == 1 else f"(H, W, {channels or 'C'})"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return a
