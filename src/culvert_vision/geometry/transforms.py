"""Rotations about the frame axes and homogeneous transforms, vectorised over leading axes."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from culvert_vision.geometry.checks import check_transform

#: Rotation from a camera's optical frame (+z forward, +x right, +y down) into the body-aligned
#: frame it is mounted in (+x forward, +y left, +z up): R_B_C. Columns are the optical axes
#: expressed in the body frame: x_C = -y_B, y_C = -z_B, z_C = +x_B (paper III-B).
R_OPTICAL_FROM_BODY: NDArray[np.float64] = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
)


def Rz(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation about +z by ``angle`` rad (right-hand rule). Shape (..., 3, 3) for angle (...)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def Ry(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation about +y by ``angle`` rad. Positive angles turn +x towards -z (a camera looking
    along +x tilts down). Shape (..., 3, 3) for angle (...)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 2] = c, s
    R[..., 1, 1] = 1.0
    R[..., 2, 0], R[..., 2, 2] = -s, c
    return R


def make_transform(R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous transform from rotations (..., 3, 3) and translations (..., 3)."""
    R_ = np.asarray(R, dtype=np.float64)
    t_ = np.asarray(t, dtype=np.float64)
    if R_.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {R_.shape}")
    if t_.shape[-1:] != (3,):
        raise ValueError(f"t must have shape (..., 3), got {t_.shape}")
    shape = np.broadcast_shapes(R_.shape[:-2], t_.shape[:-1])
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = R_
    T[..., :3, 3] = t_
    T[..., 3, 3] = 1.0
    return T


def translation(t: ArrayLike) -> NDArray[np.float64]:
    """Pure translation transform(s), shape (..., 4, 4) for t (..., 3)."""
    t_ = np.asarray(t, dtype=np.float64)
    return make_transform(np.broadcast_to(np.eye(3), (*t_.shape[:-1], 3, 3)), t_)


def rotation_transform(R: ArrayLike) -> NDArray[np.float64]:
    """Pure rotation transform(s), shape (..., 4, 4) for R (..., 3, 3)."""
    R_ = np.asarray(R, dtype=np.float64)
    return make_transform(R_, np.zeros((*R_.shape[:-2], 3)))


def invert_transform(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of rigid transforms (..., 4, 4): T_B_A from T_A_B, without a general inverse."""
    T_ = check_transform(T)
    R = T_[..., :3, :3]
    t = T_[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_transform(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def apply_transform(T_A_B: ArrayLike, p_B: ArrayLike) -> NDArray[np.float64]:
    """Map points ``p_B`` (..., 3) into frame A with ``T_A_B`` (4, 4) or (K, 4, 4).

    With a batch of K transforms and points (N, 3) the result is (K, N, 3); with one transform
    it has the shape of ``p_B``.
    """
    T = np.asarray(T_A_B, dtype=np.float64)
    p = np.asarray(p_B, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T_A_B must have shape (..., 4, 4), got {T.shape}")
    if p.shape[-1:] != (3,):
        raise ValueError(f"p_B must have shape (..., 3), got {p.shape}")
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    if T.ndim == 2:
        return p @ R.T + t
    # Batch: (K, 4, 4) x (N, 3) -> (K, N, 3).
    return np.einsum("kij,nj->kni", R, p.reshape(-1, 3)) + t[:, None, :]
