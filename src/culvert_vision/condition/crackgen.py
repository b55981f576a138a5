"""Generated training images for the crack segmenter: domain randomisation, so that a model
learns what a crack looks like on any wall rather than on one renderer's walls.

Every sample is a grey wall texture (concrete, asphalt, masonry with mortar courses,
board-formed concrete with formwork lines, corrugated metal), stains, water streaks, pores,
light falloff and shadows, and (in most samples) cracks drawn as tortuous, branching random
walks whose width varies along them (1 to 15 px), then blur, sensor noise and JPEG. The hard
negatives that a ridge filter confuses with cracks (mortar joints, formwork lines, pores,
edges of stains) are drawn in samples with and without cracks. The mask is the crack's drawn
width: what a person labelling the photo would paint. Pure numpy/SciPy (PIL for JPEG)."""

from __future__ import annotations

import io
import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

F32 = NDArray[np.float32]
TEXTURES = ("concrete", "asphalt", "pavement", "masonry", "formwork", "corrugated")
#: How often each texture is drawn: granular pavement and plain concrete most (the walls
#: whose faint hairline cracks are hardest to tell from their grain).
TEXTURE_P = (0.22, 0.14, 0.24, 0.16, 0.16, 0.08)


def _noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> F32:
    """Unit-variance Gaussian noise smoothed at ``sigma`` px (H, W); coarse scales are drawn on
    a decimated grid and interpolated up (a wide Gaussian at full size costs far more)."""
    q = max(1, int(sigma / 2))
    small = (-(-shape[0] // q) + 2, -(-shape[1] // q) + 2)
    n = ndi.gaussian_filter(rng.standard_normal(small).astype(np.float32), sigma / q)
    if q > 1:
        n = ndi.zoom(n, q, order=1)[q : q + shape[0], q : q + shape[1]]
    else:
        n = n[1 : 1 + shape[0], 1 : 1 + shape[1]]
    return np.asarray(n / (n.std() + 1e-6), dtype=np.float32)


def _fractal(rng: np.random.Generator, shape: tuple[int, int], roughness: float) -> F32:
    """Sum of noise octaves (sigma 1 to 32 px), amplitude ~ sigma**roughness (H, W)."""
    out = np.zeros(shape, np.float32)
    for s in (1.0, 2.0, 4.0, 8.0, 16.0, 32.0):
        out += np.float32(s**roughness) * _noise(rng, shape, s)
    return np.asarray(out / (out.std() + 1e-6), dtype=np.float32)


def _lines(shape: tuple[int, int], period: float, width: float, angle: float, phase: float) -> F32:
    """Soft parallel lines (H, W) in [0, 1]: ``width`` px wide every ``period`` px."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    d = xx * math.cos(angle) + yy * math.sin(angle) + phase
    dist = np.abs((d % period) - period / 2)
    return np.clip(width / 2 + 0.7 - dist, 0.0, 1.0).astype(np.float32)


def _masonry(rng: np.random.Generator, shape: tuple[int, int]) -> F32:
    """Mortar joints of a coursed wall (H, W) in [0, 1]: bed joints and staggered head joints."""
    H, W = shape
    course = rng.uniform(20, 90)
    unit = course * rng.uniform(1.2, 3.5)
    jw = rng.uniform(2, 10)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    yy = yy + rng.uniform(0, course)
    row = np.floor(yy / course)
    xs = xx + (row % 2) * unit / 2 + rng.uniform(0, unit)
    dy = np.abs((yy % course) - course / 2)
    dx = np.abs((xs % unit) - unit / 2)
    bed = np.clip(jw / 2 + 0.7 - (course / 2 - dy), 0, 1)
    head = np.clip(jw / 2 + 0.7 - (unit / 2 - dx), 0, 1)
    m = np.maximum(bed, head)
    if rng.random() < 0.5:  # rotate the wall a little
        m = ndi.rotate(m, rng.uniform(-20, 20), reshape=False, order=0, mode="reflect")
    return np.asarray(m, dtype=np.float32)


def _aggregate(rng: np.random.Generator, img: F32, shape: tuple[int, int]) -> F32:
    """Granular pavement: strong grain at 1-3 px, and stones (light and dark blobs of 2-8 px,
    some elongated) packed over it: the texture in which thin faint cracks hide."""
    grain = _noise(rng, shape, rng.uniform(0.5, 1.2)) * np.float32(rng.uniform(0.04, 0.14))
    img = img + grain
    n = int(shape[0] * shape[1] * rng.uniform(0.002, 0.02))
    stones = np.zeros(shape, np.float32)
    rr, cc = rng.integers(0, shape[0], n), rng.integers(0, shape[1], n)
    stones[rr, cc] = rng.normal(0, 1, n).astype(np.float32)
    sig = rng.uniform(0.8, 2.5)
    stones = ndi.gaussian_filter(stones, (sig, sig * rng.uniform(0.6, 1.6))) * (6 * sig)
    img += np.clip(stones, -2, 2) * np.float32(rng.uniform(0.03, 0.12))
    return np.asarray(img, dtype=np.float32)


def _false_lines(rng: np.random.Generator, img: F32) -> F32:
    """Straight dark or light lines that are not cracks (saw-cut joints, formwork seams,
    scratches, paint marks, cable shadows): hard negatives, drawn on any texture."""
    H, W = img.shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    for _ in range(int(rng.integers(1, 4))):
        ang = rng.uniform(0, math.pi)
        d = (xx - W / 2) * math.cos(ang) + (yy - H / 2) * math.sin(ang)
        dist = np.abs(d - np.float32(rng.uniform(-0.4, 0.4) * max(H, W)))
        line = np.clip(rng.uniform(0.8, 4.0) / 2 + 0.7 - dist, 0, 1)
        sign = -1.0 if rng.random() < 0.7 else 1.0
        img = img * (1 + np.float32(sign * rng.uniform(0.05, 0.3)) * line)
    return img


def _background(rng: np.random.Generator, shape: tuple[int, int], texture: str) -> F32:
    """A wall texture (H, W), brightness around 0.5, and its hard negatives."""
    base = np.float32(rng.uniform(0.25, 0.75))
    tex = _fractal(rng, shape, rng.uniform(-0.3, 0.8)) * np.float32(rng.uniform(0.02, 0.12))
    img = base + tex
    if texture == "asphalt":
        grains = _noise(rng, shape, rng.uniform(0.6, 1.5))
        img += grains * np.float32(rng.uniform(0.03, 0.1))
    elif texture == "pavement":
        img = _aggregate(rng, img, shape)
    elif texture == "concrete" and rng.random() < 0.5:
        img += _noise(rng, shape, rng.uniform(0.5, 1.2)) * np.float32(rng.uniform(0.01, 0.05))
    elif texture == "masonry":
        joints = _masonry(rng, shape)
        sign = 1.0 if rng.random() < 0.6 else -1.0  # recessed dark joints, or light mortar
        img += np.float32(sign * rng.uniform(0.05, 0.25)) * joints * base
        unit_shade = ndi.gaussian_filter(_noise(rng, shape, 30.0), 2)
        img += unit_shade * np.float32(rng.uniform(0.0, 0.08))
    elif texture == "formwork":
        period, ang = rng.uniform(40, 160), rng.uniform(0, math.pi)
        lines = _lines(shape, period, rng.uniform(0.8, 3.0), ang, rng.uniform(0, period))
        img -= lines * np.float32(rng.uniform(0.03, 0.2)) * base
        grain = _noise(rng, shape, 1.0)
        grain = ndi.gaussian_filter1d(grain, 8.0, axis=int(rng.integers(2)))
        img += grain * np.float32(rng.uniform(0.0, 0.06))
    elif texture == "corrugated":
        period, ang = rng.uniform(25, 90), rng.uniform(0, math.pi)
        H, W = shape
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        d = xx * math.cos(ang) + yy * math.sin(ang)
        img += np.float32(rng.uniform(0.05, 0.2)) * np.sin(2 * np.pi * d / period).astype(
            np.float32
        )
    # Pores and aggregate: small dark or light blobs (negatives for a thin-line detector).
    n_pores = int(rng.integers(0, 80))
    if n_pores:
        pores = np.zeros(shape, np.float32)
        rr = rng.integers(0, shape[0], n_pores)
        cc = rng.integers(0, shape[1], n_pores)
        pores[rr, cc] = rng.uniform(-1.0, 0.6, n_pores).astype(np.float32)
        pores = ndi.gaussian_filter(pores, rng.uniform(0.7, 2.0)) * 12
        img += pores * np.float32(rng.uniform(0.02, 0.1))
    return np.asarray(img, dtype=np.float32)


def _walk(
    rng: np.random.Generator, shape: tuple[int, int], start: F32 | None = None
) -> tuple[F32, F32]:
    """A crack's centreline as a tortuous random walk: points (N, 2) (row, col) every 0.5 px
    and the crack's width there (N,) in px."""
    H, W = shape
    p = (
        np.array([rng.uniform(0, H), rng.uniform(0, W)], np.float32)
        if start is None
        else start.copy()
    )
    heading = rng.uniform(0, 2 * math.pi)
    length = rng.uniform(40, 1.5 * max(H, W))
    tort = rng.uniform(0.02, 0.25)
    n = int(length / 0.5)
    # Heading: persistent drift plus a jagged component (real cracks zig-zag around grains).
    turns = np.cumsum(rng.normal(0, tort, n // 8 + 2)).repeat(8)[:n] * 0.5
    turns += ndi.gaussian_filter1d(rng.normal(0, 0.6, n), rng.uniform(1, 6))
    hd = heading + turns
    steps = 0.5 * np.stack([np.sin(hd), np.cos(hd)], -1).astype(np.float32)
    pts = p[None, :] + np.cumsum(steps, axis=0)
    # Widths: half the cracks hairlines (0.6-3 px, where faint thin cracks are missed), the
    # rest 1-15 px; under 1 px the crack is drawn at its partial coverage but labelled 1 px.
    if rng.random() < 0.5:
        w0 = math.exp(rng.uniform(math.log(0.6), math.log(3.0)))
    else:
        w0 = math.exp(rng.uniform(math.log(1.0), math.log(15.0)))
    wv = ndi.gaussian_filter1d(rng.normal(0, 1, n), rng.uniform(20, 120))
    wv = wv / (np.abs(wv).max() + 1e-6)
    width = w0 * np.exp(rng.uniform(0.0, 0.5) * wv)
    taper = np.minimum(1.0, np.minimum(np.arange(n), np.arange(n)[::-1]) / rng.uniform(10, 80))
    width = np.maximum(width * (0.35 + 0.65 * taper), min(w0, 1.0) * 0.8)
    return pts.astype(np.float32), width.astype(np.float32)


def _cracks(rng: np.random.Generator, shape: tuple[int, int]) -> tuple[F32, F32]:
    """Centreline points (N, 2) and widths (N,) of one to three cracks with branches."""
    pts, wid = [], []
    for _ in range(int(rng.integers(1, 4))):
        p, w = _walk(rng, shape)
        pts.append(p)
        wid.append(w)
        for _ in range(int(rng.poisson(0.8))):  # branches leave from a point of the crack
            k = int(rng.integers(0, len(p)))
            bp, bw = _walk(rng, shape, p[k])
            m = int(len(bp) * rng.uniform(0.2, 0.7))
            pts.append(bp[:m])
            wid.append(np.minimum(bw[:m], w[k]) * np.float32(rng.uniform(0.4, 1.0)))
    return np.concatenate(pts), np.concatenate(wid)


def _render_cracks(
    rng: np.random.Generator, img: F32, pts: F32, wid: F32
) -> tuple[F32, NDArray[np.bool_]]:
    """Darken the wall along the cracks and return (image, mask): the mask is every pixel
    within half the crack's width of its centreline."""
    H, W = img.shape
    inside = (pts[:, 0] >= -20) & (pts[:, 0] < H + 20) & (pts[:, 1] >= -20) & (pts[:, 1] < W + 20)
    pts, wid = pts[inside], wid[inside]
    if pts.shape[0] == 0:
        return img, np.zeros(img.shape, bool)
    pad = 24
    seeds = np.ones((H + 2 * pad, W + 2 * pad), bool)
    r = np.clip(np.rint(pts[:, 0]).astype(int) + pad, 0, H + 2 * pad - 1)
    c = np.clip(np.rint(pts[:, 1]).astype(int) + pad, 0, W + 2 * pad - 1)
    wmap = np.zeros(seeds.shape, np.float32)
    np.maximum.at(wmap, (r, c), wid)
    seeds[r, c] = False
    d, (ir, ic) = ndi.distance_transform_edt(seeds, return_indices=True)
    d = d[pad:-pad, pad:-pad].astype(np.float32)
    half = wmap[ir, ic][pad:-pad, pad:-pad] / 2
    mask = d <= np.maximum(half, 0.5)
    # Darkness: deep in the middle of a wide crack, shallower (and blurred) in a hairline;
    # from faint (12 % darker: sealed or dusty pavement cracks) to deep shadow.
    depth = np.float32(math.exp(rng.uniform(math.log(0.12), math.log(0.9))))
    core = np.clip(half + 0.6 - d, 0, 1) * np.clip(0.6 + 0.3 * half, 0, 1)
    core = core * np.clip(2 * half, 0.5, 1)  # a sub-pixel crack darkens at its coverage
    core = core * (1 + 0.3 * _noise(rng, img.shape, 1.5))
    out = img * (1 - depth * np.clip(core, 0, 1))
    if rng.random() < 0.3:  # a light, chipped rim along the crack's edges
        rim = np.clip(1.0 - np.abs(d - half - 1.5) / 1.5, 0, 1) * (d > half)
        out += np.float32(rng.uniform(0.02, 0.1)) * rim
    return out.astype(np.float32), mask


def _stains(rng: np.random.Generator, img: F32) -> F32:
    """Soft dark or light stains and vertical water streaks."""
    shape = img.shape
    for _ in range(int(rng.integers(0, 3))):
        blob = _noise(rng, shape, rng.uniform(10, 40)) > rng.uniform(0.5, 1.5)
        soft = ndi.gaussian_filter(blob.astype(np.float32), rng.uniform(2, 10))
        img = img * (1 + np.float32(rng.uniform(-0.35, 0.25)) * soft)
    if rng.random() < 0.3:
        streak = ndi.gaussian_filter1d(_noise(rng, shape, 3.0), 40.0, axis=0)
        streak = np.clip(streak, 0, None)
        img = img * (1 - np.float32(rng.uniform(0.1, 0.4)) * streak / (streak.max() + 1e-6))
    return img


def _light(rng: np.random.Generator, img: F32) -> F32:
    """Light falloff (a smooth gradient or a spot) and an occasional hard shadow edge."""
    H, W = img.shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    cy, cx = rng.uniform(-0.5, 1.5) * H, rng.uniform(-0.5, 1.5) * W
    r2 = ((yy - cy) ** 2 + (xx - cx) ** 2) / (rng.uniform(0.5, 3.0) * max(H, W)) ** 2
    img = img * np.float32(rng.uniform(0.6, 1.4)) / (1 + r2)
    if rng.random() < 0.15:
        ang = rng.uniform(0, math.pi)
        d = (xx - W / 2) * math.cos(ang) + (yy - H / 2) * math.sin(ang) + rng.uniform(-H, H) / 2
        img = img * (
            1 - np.float32(rng.uniform(0.2, 0.6)) * (1 / (1 + np.exp(np.clip(-d / 1.5, -30, 30))))
        )
    return img.astype(np.float32)


def _camera(rng: np.random.Generator, img: F32) -> NDArray[np.uint8]:
    """Blur, noise, a tone curve and JPEG: the sRGB uint8 grey image (H, W)."""
    from PIL import Image

    if rng.random() < 0.2:  # a lower-resolution sensor, upsampled
        f = rng.uniform(1.3, 2.0)
        small = ndi.zoom(img, 1 / f, order=1)
        img = ndi.zoom(small, np.array(img.shape) / np.array(small.shape), order=1)[
            : img.shape[0], : img.shape[1]
        ]
    img = ndi.gaussian_filter(img, rng.uniform(0.0, 1.5))
    img = img + rng.normal(0, rng.uniform(0.0, 0.04), img.shape).astype(np.float32)
    img = np.clip(img, 0, 1) ** np.float32(rng.uniform(0.7, 1.4))
    u8 = np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)
    if rng.random() < 0.7:
        buf = io.BytesIO()
        Image.fromarray(u8).save(buf, format="JPEG", quality=int(rng.integers(35, 95)))
        buf.seek(0)
        with Image.open(buf) as im:
            u8 = np.asarray(im.convert("L"))
    return u8


def generate_sample(
    rng: np.random.Generator, size: int = 192, p_crack: float = 0.8
) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """One generated wall: the grey sRGB image (size, size) uint8 and its crack mask (size,
    size) bool (empty when the sample has no crack, with probability 1 - ``p_crack``)."""
    shape = (size, size)
    texture = TEXTURES[int(rng.choice(len(TEXTURES), p=TEXTURE_P))]
    img = _background(rng, shape, texture)
    img = _stains(rng, img)
    if rng.random() < 0.25:
        img = _false_lines(rng, img)
    mask = np.zeros(shape, bool)
    if rng.random() < p_crack:
        pts, wid = _cracks(rng, shape)
        img, mask = _render_cracks(rng, img, pts, wid)
    img = _light(rng, img)
    return _camera(rng, img), mask
