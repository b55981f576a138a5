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
    """A (n, n, C) tile and its mip levels, flattened per channel with a one-texel wrapped
    border (so bilinear neighbours need no modulo): ``data`` (C, total) float32."""

    data: NDArray[np.float32]
    sizes: NDArray[np.intp]  # (levels,) texels per side
    offsets: NDArray[np.intp]  # (levels,) start of each level in the flat arrays
    period_x_m: float
    period_s_m: float
    #: Level 0 as (C, n * n) complex128: each element packs a texel's four bilinear corners
    #: (v00, v01, v10, v11) as float32, so one gather fetches all four.
    quads: NDArray[np.complex128]

    @property
    def levels(self) -> int:
        return int(self.sizes.shape[0])

    @property
    def channels(self) -> int:
        return int(self.data.shape[0])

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
        sizes = np.array([lv.shape[0] for lv in levels], dtype=np.intp)
        padded = [np.pad(lv, ((0, 1), (0, 1), (0, 0)), mode="wrap") for lv in levels]
        offsets = np.concatenate([[0], np.cumsum((sizes + 1) ** 2)[:-1]]).astype(np.intp)
        data = np.concatenate([p.reshape(-1, tile.shape[2]) for p in padded], axis=0)
        p0 = padded[0]
        corners = np.stack([p0[:-1, :-1], p0[:-1, 1:], p0[1:, :-1], p0[1:, 1:]], axis=-1)
        quads = np.ascontiguousarray(np.moveaxis(corners, 2, 0).reshape(tile.shape[2], n * n, 4))
        return cls(
            np.ascontiguousarray(data.T),
            sizes,
            offsets,
            float(period_x_m),
            float(period_s_m),
            quads.view(np.complex128).reshape(tile.shape[2], n * n),
        )

    def sample(
        self,
        x_m: NDArray[np.float32],
        s_m: NDArray[np.float32],
        footprint_m: NDArray[np.float32],
        channels: tuple[int, ...] | None = None,
        bilinear_below: float = 0.35,
    ) -> list[NDArray[np.float32]]:
        """Samples at the mip level matching the pixel footprint (M,) each: one array per
        channel asked for (default: all). Bilinear where texels are magnified (a texel spans
        about three pixels or more: footprint below ``bilinear_below`` texels; fields whose level
        sets are drawn, like cracks, want 1.0), nearest elsewhere (the level is pre-filtered)."""
        chans = tuple(channels) if channels is not None else tuple(range(self.channels))
        n0 = float(self.sizes[0])
        rel = footprint_m * F32(n0 / self.period_x_m)  # pixel footprint in level-0 texels
        # Bilinear only where a texel spans several pixels (where blocks would show).
        mag = rel < F32(bilinear_below)
        n_mag = int(np.count_nonzero(mag))
        M = x_m.shape[0]
        if n_mag == M:
            return self._bilinear(x_m, s_m, chans)
        if n_mag == 0:
            return self._nearest(x_m, s_m, self._level(rel), chans)
        out = [np.empty(M, np.float32) for _ in chans]
        im = np.flatnonzero(mag)
        inn = np.flatnonzero(~mag)
        for o, v in zip(out, self._bilinear(x_m[im], s_m[im], chans), strict=True):
            o[im] = v
        for o, v in zip(
            out, self._nearest(x_m[inn], s_m[inn], self._level(rel[inn]), chans), strict=True
        ):
            o[inn] = v
        return out

    def _level(self, rel: NDArray[np.float32]) -> NDArray[np.intp]:
        """Mip level for footprints ``rel`` in level-0 texels (level l averages 2^l texels)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            lev_f = np.log2(np.maximum(rel, F32(1.0)))
        return np.minimum(lev_f, F32(self.levels - 1)).astype(np.intp)

    def _uv(
        self, x_m: NDArray[np.float32], s_m: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        u = x_m * F32(1.0 / self.period_x_m)
        u -= np.floor(u)
        v = s_m * F32(1.0 / self.period_s_m)
        v -= np.floor(v)
        return u, v

    def _nearest(
        self,
        x_m: NDArray[np.float32],
        s_m: NDArray[np.float32],
        lev: NDArray[np.intp],
        chans: tuple[int, ...],
    ) -> list[NDArray[np.float32]]:
        u, v = self._uv(x_m, s_m)
        size_i = self.sizes[lev]
        size = size_i.astype(np.float32)
        iu = (u * size).astype(np.intp)  # intp: numpy gathers with int32 indices are ~3x slower
        iv = (v * size).astype(np.intp)
        idx = self.offsets[lev] + iv * (size_i + 1) + iu
        return [self.data[c][idx] for c in chans]

    def _bilinear(
        self, x_m: NDArray[np.float32], s_m: NDArray[np.float32], chans: tuple[int, ...]
    ) -> list[NDArray[np.float32]]:
        u, v = self._uv(x_m, s_m)
        n0 = int(self.sizes[0])
        u *= F32(n0)
        v *= F32(n0)
        iu = u.astype(np.intp)
        iv = v.astype(np.intp)
        fu = u - iu
        fv = v - iv
        np.minimum(iu, n0 - 1, out=iu)  # u == 1.0 after float rounding
        np.minimum(iv, n0 - 1, out=iv)
        i00 = iv * n0 + iu
        out = []
        for c in chans:
            q = self.quads[c][i00].view(np.float32).reshape(-1, 4)
            a = q[:, 0]
            top = a + (q[:, 1] - a) * fu
            a = q[:, 2]
            bot = a + (q[:, 3] - a) * fu
            bot -= top
            bot *= fv
            bot += top
            out.append(bot)
        return out


def make_wall_textures(
    g: np.random.Generator, circumference_m: float, n: int = 256
) -> tuple[MipTexture, MipTexture]:
    """The two textures the renderer uses.

    macro (period ~2 m): channels 0 blotches (albedo variation), 1 edge noise (irregular defect
    outlines), 2 crack field (cracks along its 0.5 level set), 3 gate noise (which stretches of
    crack are open), 4 streak noise (stretched by the caller), 5 and 6 the crack field's
    gradient d/dx, d/ds per metre.
    micro (period ~0.25 m): channels 0 grain, 1 d(grain)/dx and 2 d(grain)/ds per metre.
    """
    k = max(1, round(circumference_m / 2.0))
    per_s = circumference_m / k
    per_x = 2.0
    blot = _spectral_noise(g, n, (n / 16, n / 1.5), slope=1.5)
    edge = _spectral_noise(g, n, (n / 48, n / 6), slope=1.0)
    # Cracks run along the 0.5 level set of a smooth field (signed, so it stays sharp under
    # bilinear magnification); the caller samples it stretched, for long, wandering cracks.
    crack = _spectral_noise(g, n, (n / 40, n / 10), slope=0.3)
    cgx, cgs = _gradient(crack, per_x / n)
    gate = _spectral_noise(g, n, (n / 12, n / 3), slope=1.0)  # which stretches have opened
    streak = _spectral_noise(g, n, (n / 64, n / 8), slope=0.8)
    macro = MipTexture.build(
        np.stack([blot, edge, crack, gate, streak, cgx, cgs], -1), per_x, per_s
    )

    km = max(1, round(circumference_m / 0.25))
    grain = _spectral_noise(g, n, (2.0, n / 4), slope=0.6)
    mgx, mgs = _gradient(grain, 0.25 / n)
    micro = MipTexture.build(np.stack([grain, mgx, mgs], -1), 0.25, circumference_m / km)
    return macro, micro
