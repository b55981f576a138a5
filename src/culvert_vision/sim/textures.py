"""Tileable procedural noise in wall coordinates, with a mip pyramid so distant pixels sample
pre-filtered texels (no shimmering) and close-ups sample fine ones. Pure numpy.

Wall coordinates are (x along the culvert, s = wall angle x radius, both in metres). A texture
tiles with period ``period_x_m`` along x and ``period_s_m`` around the wall; the caller picks
``period_s_m`` so a whole number of tiles fits the circumference (no seam at the crown).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F32 = np.float32


def _spectral_noise(
    g: np.random.Generator, n: int, wavelengths_px: tuple[float, float], slope: float = 1.0
) -> NDArray[np.float64]:
    """Tileable noise (n, n) with power between two wavelengths (pixels), normalised to [0, 1]."""
    white = g.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    k = np.hypot(f[:, None], f[None, :])
    k[0, 0] = 1.0
    lo, hi = 1.0 / wavelengths_px[1], 1.0 / wavelengths_px[0]
    filt = np.where((k >= lo) & (k <= hi), k ** (-slope), 0.0)
    filt[0, 0] = 0.0
    out = np.real(np.fft.ifft2(np.fft.fft2(white) * filt))
    out -= out.min()
    out /= max(out.max(), 1e-12)
    return out


def _gradient(
    field: NDArray[np.float64], texel_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Periodic gradient (d/dx, d/ds) per metre of a tile indexed [s, x]."""
    gx = (np.roll(field, -1, axis=1) - np.roll(field, 1, axis=1)) / (2 * texel_m)
    gs = (np.roll(field, -1, axis=0) - np.roll(field, 1, axis=0)) / (2 * texel_m)
    return gx, gs


@dataclass(frozen=True)
class MipTexture:
    """A (n, n, C) tile and its mip levels, flattened: ``data`` (sum n_l^2, C) float32."""

    data: NDArray[np.float32]
    sizes: NDArray[np.int64]  # (levels,)
    offsets: NDArray[np.int64]  # (levels,)
    period_x_m: float
    period_s_m: float

    @property
    def levels(self) -> int:
        return int(self.sizes.shape[0])

    @property
    def channels(self) -> int:
        return int(self.data.shape[1])

    @classmethod
    def build(cls, tile: NDArray[np.float64], period_x_m: float, period_s_m: float) -> MipTexture:
        """Build the pyramid of a tile (n, n, C), n a power of two, indexed [s, x, channel]."""
        n = tile.shape[0]
        if tile.shape[1] != n or n & (n - 1):
            raise ValueError(f"tile must be square with a power-of-two side, got {tile.shape}")
        levels = [tile.astype(np.float32)]
        while levels[-1].shape[0] > 4:
            t = levels[-1]
            levels.append(0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2]))
        sizes = np.array([lv.shape[0] for lv in levels], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(sizes**2)[:-1]]).astype(np.int64)
        data = np.concatenate([lv.reshape(-1, tile.shape[2]) for lv in levels], axis=0)
        return cls(np.ascontiguousarray(data), sizes, offsets, float(period_x_m), float(period_s_m))

    def sample(
        self, x_m: NDArray[np.float32], s_m: NDArray[np.float32], footprint_m: NDArray[np.float32]
    ) -> NDArray[np.float32]:
        """Bilinear sample at the mip level matching the pixel footprint: (M, C) for (M,)."""
        n0 = float(self.sizes[0])
        texel0 = self.period_x_m / n0
        with np.errstate(divide="ignore", invalid="ignore"):
            lev = np.log2(np.maximum(footprint_m, F32(1e-6)) * F32(1.0 / texel0))
        lev = np.clip(lev, 0, self.levels - 1).astype(np.int32)
        size = self.sizes[lev].astype(np.float32)
        u = (x_m * F32(1.0 / self.period_x_m)) % F32(1.0) * size - F32(0.5)
        v = (s_m * F32(1.0 / self.period_s_m)) % F32(1.0) * size - F32(0.5)
        u0 = np.floor(u)
        v0 = np.floor(v)
        fu = (u - u0)[:, None]
        fv = (v - v0)[:, None]
        isz = size.astype(np.int64)
        iu0 = u0.astype(np.int64) % isz
        iv0 = v0.astype(np.int64) % isz
        iu1 = (iu0 + 1) % isz
        iv1 = (iv0 + 1) % isz
        base = self.offsets[lev]
        r0 = base + iv0 * isz
        r1 = base + iv1 * isz
        d = self.data
        top = d[r0 + iu0] * (1 - fu) + d[r0 + iu1] * fu
        bot = d[r1 + iu0] * (1 - fu) + d[r1 + iu1] * fu
        out: NDArray[np.float32] = (top * (1 - fv) + bot * fv).astype(np.float32, copy=False)
        return out


def make_wall_textures(
    g: np.random.Generator, circumference_m: float, n: int = 256
) -> tuple[MipTexture, MipTexture]:
    """The two textures the renderer uses.

    macro (period ~2 m): channels 0 blotches (albedo variation), 1 edge noise (irregular defect
    outlines), 2 crack field (cracks run along its 0.5 level set), 3 |grad| of the crack field
    per metre, 4 streak noise (stretched along the wall angle by the sampler's caller).
    micro (period ~0.25 m): channels 0 grain, 1 d(grain)/dx and 2 d(grain)/ds per metre.
    """
    k = max(1, round(circumference_m / 2.0))
    per_s = circumference_m / k
    per_x = 2.0
    blot = _spectral_noise(g, n, (n / 16, n / 1.5), slope=1.5)
    edge = _spectral_noise(g, n, (n / 48, n / 6), slope=1.0)
    crack = _spectral_noise(g, n, (n / 40, n / 14), slope=0.5)
    gx, gs = _gradient(crack, per_x / n)
    gmag = np.hypot(gx, gs)
    streak = _spectral_noise(g, n, (n / 64, n / 8), slope=0.8)
    macro = MipTexture.build(np.stack([blot, edge, crack, gmag, streak], -1), per_x, per_s)

    km = max(1, round(circumference_m / 0.25))
    grain = _spectral_noise(g, n, (2.0, n / 4), slope=0.6)
    mgx, mgs = _gradient(grain, 0.25 / n)
    micro = MipTexture.build(np.stack([grain, mgx, mgs], -1), 0.25, circumference_m / km)
    return macro, micro
