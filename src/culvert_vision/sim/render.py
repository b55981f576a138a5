"""Renderer of the simulated culvert: vectorised numpy ray casting against the cylinder.

One render casts a ray per pixel (closed form against the circular wall and the water plane),
mirrors water hits back to the wall, and shades all wall points in one batch:

* geometry: the wall is displaced radially by corrugations, joints and the depth profiles of
  defects (a second ray-cylinder pass at the displaced radius, first order), normals perturbed
  by the displacement's gradient (bump mapping);
* textures in wall coordinates (x, s = angle x radius) per material and defect, pre-filtered by
  each pixel's footprint so distant corrugations do not alias;
* light: the 50 W flood on the robot and the inspection light beside camera-2 (inverse-square
  falloff, Lambert, beam profiles), daylight near the portals and nearly none elsewhere;
* camera: auto exposure, vignetting, shot + read noise, sRGB; a z-depth map with stereo-like
  noise growing as z^2 and holes on water, dark surfaces and beyond range; a per-pixel defect id
  mask (0 = none, i + 1 = ``scene.defects[i]``).

All arrays are float32 and flat over pixels; no Python loop runs over pixels (loops run over the
few defects in view).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.core.defects import INVERT_KINDS, kind_entry
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.seeding import rng_for
from culvert_vision.sim.looks import (
    INVERT_LOOKS,
    WALL_LOOKS,
    Patch,
    Region,
    invert_patch,
    smooth,
)
from culvert_vision.sim.looks import crack_coverage as crack_coverage  # its importers'
from culvert_vision.sim.scene import TWO_PI, Defect, Scene
from culvert_vision.sim.textures import make_wall_textures

F32 = np.float32
FArr = NDArray[np.float32]

#: Surface codes of :attr:`RenderResult.surface`.
SURF_NONE, SURF_WALL, SURF_WATER, SURF_INVERT_DEFECT = 0, 1, 2, 3

_MATERIAL_IDS = {"corrugated_metal": 0, "concrete": 1, "stone_masonry": 2}
#: Linear-RGB albedo of each material (dull galvanised steel, weathered concrete, sandstone).
_MATERIAL_ALBEDO = np.array(
    [[0.30, 0.28, 0.25], [0.40, 0.38, 0.35], [0.36, 0.30, 0.23]], dtype=np.float32
)
_MATERIAL_SPEC = np.array([0.06, 0.01, 0.01], dtype=np.float32)


@dataclass(frozen=True)
class LightState:
    """Which lights are on: the flood (on/off) and the inspection light (level 0-1)."""

    flood: bool = True
    inspection: float = 0.0


@dataclass(frozen=True)
class CameraModel:
    """Sensor and optics of a simulated camera beyond its intrinsics."""

    read_noise: float = 0.0025  # std of the read noise, fraction of full scale
    shot_noise: float = 0.005  # variance of the shot noise per unit signal (full scale = 1)
    vignetting: float = 1.0  # exponent weight of the cos^4 falloff (0 = none)
    target_level: float = 0.5  # auto exposure puts the 99th percentile here
    max_gain: float = 3.0  # auto exposure cannot brighten beyond this (a dark scene stays dark)
    min_gain: float = 0.002


@dataclass(frozen=True)
class DepthModel:
    """Stereo depth errors of camera-1: sigma_z = k z^2, holes below ``min_level``."""

    k_per_m: float = 0.0025
    min_level: float = 0.012  # darker pixels (exposed, linear) get no depth
    range_m: tuple[float, float] = (0.3, 20.0)
    block_px: int = 4  # the noise is correlated over blocks of this size (matching windows)


@dataclass
class RenderResult:
    """Images of one render, all (H, W): ``rgb`` uint8 (H, W, 3); ``depth`` float32 with noise
    and NaN holes (None unless asked); ``depth_true`` float32 noiseless z-depth of the first
    surface (NaN where the ray leaves the culvert); ``mask`` int16 defect ids; ``surface``
    uint8 codes (0 none/outside, 1 wall, 2 water, 3 defect on the water)."""

    rgb: NDArray[np.uint8]
    depth: FArr | None
    depth_true: FArr
    mask: NDArray[np.int16]
    surface: NDArray[np.uint8]
    exposure: float
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class _Pixels:
    rays: FArr  # (2, N): x and y of the pixel rays with z = 1
    ray_len: FArr  # (N,) |ray|
    vignette: FArr  # (N,)
    focal: float
    #: Scratch buffers reused by every render of this camera (fresh 60 MB arrays per frame
    #: cost page faults): radiance (3, N) and exposed level (N,).
    radiance: FArr
    level: FArr


@dataclass
class _WallPoints:
    """Wall points being shaded (all (M,) float32 unless noted), filled stage by stage:
    positions ``P`` and unit view rays ``V`` (3, M), wall coordinates (``x``, angle ``ang``,
    arc ``s``), the footprint ``fp`` (m per px along the wall), the section index ``mat``, the
    outward displacement ``h`` and its gradient (``hx``, ``hs``), bump strength ``rough``,
    specular weight ``spec``, and the textures sampled at the points."""

    P: FArr
    V: FArr
    x: FArr
    ang: FArr
    s: FArr
    sin_a: FArr
    cos_a: FArr
    cos_inc: FArr
    fp: FArr
    mat: NDArray[np.intp]
    h: FArr
    hx: FArr
    hs: FArr
    rough: FArr
    spec: FArr
    blot: FArr = field(default_factory=lambda: np.empty(0, np.float32))
    edge: FArr = field(default_factory=lambda: np.empty(0, np.float32))
    grain: FArr = field(default_factory=lambda: np.empty(0, np.float32))
    gx: FArr = field(default_factory=lambda: np.empty(0, np.float32))
    gs: FArr = field(default_factory=lambda: np.empty(0, np.float32))
    f: FArr = field(default_factory=lambda: np.empty(0, np.float32))


def _hash2(a: FArr, b: FArr) -> FArr:
    """Cheap deterministic hash of two integer-valued arrays to [0, 1)."""
    h = np.sin(a * F32(12.9898) + b * F32(78.233)) * F32(43758.5453)
    return (h - np.floor(h)).astype(np.float32, copy=False)


def _half_vector_cos(pos: FArr, P: FArr, view: FArr, n: FArr) -> tuple[FArr, FArr]:
    """Blinn-Phong terms of a light at ``pos`` (3,) for points ``P`` (3,M) seen along unit
    ``view`` (3,M) with unit normals ``n`` (3,M): the cosine between the normal and the half
    vector, and the squared distance to the light (+1e-4, so never 0), both (M,)."""
    lv = pos[:, None] - P
    d2 = lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2] + F32(1e-4)
    lv /= np.sqrt(d2)
    hv = lv - view
    hn = np.sqrt(hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]) + F32(1e-6)
    return (n[0] * hv[0] + n[1] * hv[1] + n[2] * hv[2]) / hn, d2


class SceneRenderer:
    """Renders a :class:`Scene` from any camera pose. Build once per scene (the textures take a
    fraction of a second) and call :meth:`render` per frame.

    Internals are channel-first (structure of arrays): points, directions and colours are
    (3, M) float32 so every operation runs on contiguous rows, in chunks of ``chunk_px``
    pixels that stay in cache. Scratch buffers are reused between renders, so one renderer
    must not render from two threads at once (the returned arrays are always fresh).
    """

    def __init__(self, scene: Scene, seed: int = 0, chunk_px: int = 1 << 15) -> None:
        self.scene = scene
        self.chunk_px = int(chunk_px)
        self.seed = int(seed)
        circ = TWO_PI * scene.radius_m
        # Textures depend on the scene's seed only, never on the render order.
        tex_seed = seed if scene.config.texture_seed is None else scene.config.texture_seed
        self.macro, self.micro = make_wall_textures(
            rng_for(tex_seed, "sim", "textures", scene.name), circ
        )
        self._pixels: dict[PinholeCamera, _Pixels] = {}
        #: Each defect's look (its painter in sim/looks.py), from the defect vocabulary.
        self._looks = {d.id: str(kind_entry(d.kind).sim_look) for d in scene.defects}
        self._bounds = np.array([s.x_start_m for s in scene.sections[1:]], dtype=np.float32)
        self._sections = scene.sections
        self._rows = [
            np.asarray(sec.config.tint, np.float32)
            if sec.config.tint is not None
            else _MATERIAL_ALBEDO[_MATERIAL_IDS[sec.material]]
            for sec in scene.sections
        ]
        lcfg = scene.config.lighting
        xs = np.arange(0.0, scene.length_m + 0.05, 0.05)
        self._ambient_lut = (
            lcfg.ambient_floor
            + lcfg.portal_ambient
            * (
                np.exp(-xs / lcfg.ambient_decay_m)
                + np.exp((xs - scene.length_m) / lcfg.ambient_decay_m)
            )
        ).astype(np.float32)
        lin = np.linspace(0.0, 1.0, 4096)
        srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.power(lin, 1 / 2.4) - 0.055)
        self._gamma_lut = np.round(255.0 * srgb).astype(np.uint8)

    # -- per-camera caches ---------------------------------------------------------------------
    def _pixels_for(self, cam: PinholeCamera) -> _Pixels:
        px = self._pixels.get(cam)
        if px is None:
            # Pixel-centre rays with z = 1, in float32 (no float64 grid).
            xs = ((np.arange(cam.width, dtype=np.float32) + F32(0.5)) - F32(cam.cx)) / F32(cam.fx)
            ys = ((np.arange(cam.height, dtype=np.float32) + F32(0.5)) - F32(cam.cy)) / F32(cam.fy)
            grid = np.empty((2, cam.height, cam.width), np.float32)
            grid[0] = xs[None, :]
            grid[1] = ys[:, None]
            rays = grid.reshape(2, -1)
            r2 = rays[0] * rays[0] + rays[1] * rays[1]
            r2 += F32(1.0)
            vig = F32(1.0) / (r2 * r2)  # cos^4 of the off-axis angle
            n = rays.shape[1]
            px = _Pixels(
                rays,
                np.sqrt(r2),
                vig,
                float(cam.fx),
                np.empty((3, n), np.float32),
                np.empty(n, np.float32),
            )
            if len(self._pixels) > 8:
                self._pixels.clear()
            self._pixels[cam] = px
        return px

    # -- geometry ------------------------------------------------------------------------------
    def _hit_cylinder(self, oy: Any, oz: Any, dy: FArr, dz: FArr, radius: Any) -> FArr:
        """Ray parameter t (M,) where rays o + t d leave the cylinder of ``radius`` (scalar or
        (M,)); ``oy``, ``oz`` scalars or (M,), ``dy``, ``dz`` (M,)."""
        c = self.scene.circle_S
        oy_ = oy - F32(c.center_y_m)
        oz_ = oz - F32(c.center_z_m)
        a = dy * dy + dz * dz
        a = np.maximum(a, F32(1e-12))  # a ray along the axis never meets the wall: t huge
        b = oy_ * dy + oz_ * dz
        cc = oy_ * oy_ + oz_ * oz_ - np.square(radius, dtype=np.float32)
        disc = b * b - a * cc
        np.maximum(disc, 0, out=disc)
        t = np.sqrt(disc)
        t -= b
        t /= a
        return t

    def _wall_angle(self, y: FArr, z: FArr) -> FArr:
        c = self.scene.circle_S
        ang = np.arctan2(F32(c.center_y_m) - y, z - F32(c.center_z_m))
        ang[ang < 0] += F32(TWO_PI)
        return ang

    # -- the render ----------------------------------------------------------------------------
    def render(
        self,
        camera: PinholeCamera,
        T_S_C: NDArray[np.float64],
        *,
        lights: LightState = LightState(),
        flood_S: NDArray[np.float64] | None = None,
        inspection_S: NDArray[np.float64] | None = None,
        inspection_dir_S: NDArray[np.float64] | None = None,
        noise_key: tuple[Any, ...] | None = None,
        with_depth: bool = False,
        camera_model: CameraModel = CameraModel(),
        depth_model: DepthModel = DepthModel(),
    ) -> RenderResult:
        """Render the camera at pose ``T_S_C`` (4, 4).

        ``flood_S`` (3,) is the flood light's position; ``inspection_S`` / ``inspection_dir_S``
        (3,) the inspection light's position and beam axis (camera-2's). ``noise_key`` makes the
        sensor noise a function of the key alone (None: no sensor or depth noise).
        """
        T = np.asarray(T_S_C, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_S_C must have shape (4, 4), got {T.shape}")
        px = self._pixels_for(camera)
        N = px.rays.shape[1]
        R = T[:3, :3].astype(np.float32)
        o = T[:3, 3].astype(np.float32)
        light = self._lights(lights, flood_S, inspection_S, inspection_dir_S)
        depth_true = np.full(N, np.nan, dtype=np.float32)
        surface = np.zeros(N, dtype=np.uint8)
        mask = np.zeros(N, dtype=np.int16)
        radiance = px.radiance  # every pixel is written below
        for a in range(0, N, self.chunk_px):
            sl = slice(a, min(N, a + self.chunk_px))
            rx, ry = px.rays[0, sl], px.rays[1, sl]
            # World ray directions (3, n) with camera z = 1: t along them is the z-depth.
            d = np.empty((3, rx.shape[0]), np.float32)
            for i in range(3):
                d[i] = R[i, 0] * rx + R[i, 1] * ry + R[i, 2]
            self._render_chunk(
                d, px.ray_len[sl], F32(px.focal), o, R[:, 2], light,
                radiance[:, sl], depth_true[sl], mask[sl], surface[sl],
            )  # fmt: skip

        rgb, exposure, level = self._expose(radiance, px, camera_model, noise_key, N)
        H, W = camera.height, camera.width
        out_depth = None
        if with_depth:
            out_depth = self._stereo_depth(
                depth_true, surface, level, camera, depth_model, noise_key
            )
        return RenderResult(
            rgb=rgb.reshape(H, W, 3),
            depth=None if out_depth is None else out_depth.reshape(H, W),
            depth_true=depth_true.reshape(H, W),
            mask=mask.reshape(H, W),
            surface=surface.reshape(H, W),
            exposure=exposure,
        )

    def _render_chunk(
        self,
        d: FArr,
        ray_len: FArr,
        focal: np.float32,
        o: FArr,
        zaxis: FArr,
        light: list[tuple[FArr, FArr, float, float]],
        radiance: FArr,
        depth_true: FArr,
        mask: NDArray[np.int16],
        surface: NDArray[np.uint8],
    ) -> None:
        """Trace and shade the rays ``d`` (3, n) from ``o`` (3,); fill the output views."""
        sc = self.scene
        L = F32(sc.length_m)
        t_wall = self._hit_cylinder(o[1], o[2], d[1], d[2], F32(sc.radius_m))
        if sc.config.water.depth_m > 0:
            down = d[2] < 0
            t_water = np.full(d.shape[1], np.inf, np.float32)
            t_water[down] = (F32(sc.water_z_m) - o[2]) / d[2, down]
            water = t_water < t_wall
        else:
            t_water = np.full(d.shape[1], np.inf, np.float32)
            water = np.zeros(d.shape[1], dtype=bool)

        # Direct wall hits.
        iw = np.flatnonzero(~water)
        tw = t_wall[iw]
        dw = d[:, iw]
        pw = dw * tw
        pw += o[:, None]
        inside = (pw[0] >= 0) & (pw[0] <= L)
        out_idx = iw[~inside]
        if not inside.all():
            iw, tw, pw, dw = iw[inside], tw[inside], pw[:, inside], dw[:, inside]

        # Water hits: the surface point, its rippled normal, the mirrored ray to the wall.
        ir = np.flatnonzero(water)
        trw = t_water[ir]
        dr = d[:, ir]
        pr = dr * trw
        pr += o[:, None]
        w_in = (pr[0] >= 0) & (pr[0] <= L)
        if not w_in.all():
            out_idx = np.concatenate([out_idx, ir[~w_in]])
            ir, trw, pr, dr = ir[w_in], trw[w_in], pr[:, w_in], dr[:, w_in]
        lw = ray_len[ir]
        fp_w = trw * lw / focal
        nw, dn, rr, fresnel = self._water_surface(pr, dr, lw, fp_w)
        t_ref = self._hit_cylinder(pr[1], pr[2], rr[1], rr[2], F32(sc.radius_m))
        p_ref = rr * t_ref
        p_ref += pr
        ref_in = (p_ref[0] >= 0) & (p_ref[0] <= L)
        ref_sel = np.flatnonzero(ref_in)

        # Shade every wall point (direct and mirrored) in one batch.
        n_dir = iw.shape[0]
        P = np.concatenate([pw, p_ref[:, ref_sel]], axis=1)
        V = np.concatenate([dw / ray_len[iw], rr[:, ref_sel]], axis=1)
        t_len = np.concatenate([tw * ray_len[iw], trw[ref_sel] * lw[ref_sel] + t_ref[ref_sel]])
        t_len /= focal
        rad_w, ids_w, P_disp = self._shade_wall(P, V, t_len, light, n_dir)
        radiance[:, iw] = rad_w[:, :n_dir]
        mask[iw] = ids_w[:n_dir]
        surface[iw] = SURF_WALL
        # z-depth of the displaced wall point: its distance along the camera's optical axis.
        depth_true[iw] = (
            (P_disp[0, :n_dir] - o[0]) * zaxis[0]
            + (P_disp[1, :n_dir] - o[1]) * zaxis[1]
            + (P_disp[2, :n_dir] - o[2]) * zaxis[2]
        )

        # Water: murky diffuse + Fresnel-weighted reflection of the wall (or of daylight).
        refl = np.empty((3, ir.shape[0]), dtype=np.float32)
        refl[:, ref_sel] = rad_w[:, n_dir:]
        if ref_sel.size < ir.shape[0]:
            refl[:, ~ref_in] = self._outside_radiance()[:, None]
        up = np.array([0, 0, 1], dtype=np.float32)
        e_water = self._irradiance(pr, up, light)
        e_water *= F32(1.0 / math.pi)
        alb_w = np.asarray(sc.config.water.albedo, dtype=np.float32)
        rad_water = refl * fresnel
        rad_water += alb_w[:, None] * e_water
        rad_water += self._glints(pr, dn, nw, light)
        surface[ir] = SURF_WATER
        # Defects floating on (or standing out of) the water: ice, debris.
        self._invert_defects(pr, fp_w, ir, trw, refl, rad_water, light, mask, surface, depth_true)
        radiance[:, ir] = rad_water
        if out_idx.size:
            radiance[:, out_idx] = self._outside_radiance()[:, None]

    def _water_surface(
        self, pr: FArr, dr: FArr, lw: FArr, fp_w: FArr
    ) -> tuple[FArr, FArr, FArr, FArr]:
        """At the water points ``pr`` (3, m) hit by rays ``dr`` (3, m) of lengths ``lw`` (m,):
        the rippled normal ``nw``, the unit rays ``dn``, the mirrored rays ``rr`` (all (3, m))
        and the Fresnel weight of the reflection (m,)."""
        r1, r2 = self.macro.sample(pr[0] * F32(3.0), pr[1] * F32(3.0), fp_w, (1, 4))
        rip = F32(self.scene.config.water.ripple * 4.0)
        nw = np.empty_like(pr)
        nw[0] = (r1 - F32(0.5)) * rip
        nw[1] = (r2 - F32(0.5)) * rip
        nw[2] = 1.0
        nw /= np.sqrt(nw[0] * nw[0] + nw[1] * nw[1] + F32(1.0))
        dn = dr / lw
        dot = dn[0] * nw[0] + dn[1] * nw[1] + dn[2] * nw[2]
        rr = dn - (F32(2.0) * dot) * nw
        np.abs(rr[2], out=rr[2])
        cos_w = np.clip(-dot, 0, 1)
        fresnel = F32(1.0) - cos_w
        fresnel *= fresnel * fresnel * fresnel * fresnel
        fresnel *= F32(0.65)
        fresnel += F32(0.3 + 0.65 * 0.02)
        return nw, dn, rr, fresnel

    def _invert_defects(
        self,
        pr: FArr,
        fp_w: FArr,
        ir: NDArray[np.intp],
        trw: FArr,
        refl: FArr,
        rad_water: FArr,
        light: list[tuple[FArr, FArr, float, float]],
        mask: NDArray[np.int16],
        surface: NDArray[np.uint8],
        depth_true: FArr,
    ) -> None:
        """Paint the invert defects onto the water points ``pr`` (3, m) (rays ``ir``, at
        distances ``trw``): their radiance into ``rad_water`` (3, m), over the reflection
        ``refl``, and their ids, surface code and depth into the output views."""
        sc = self.scene
        up = np.array([0, 0, 1], dtype=np.float32)
        inv = [(i, df) for i, df in enumerate(sc.defects) if df.kind in INVERT_KINDS]
        if inv and ir.size:
            xw = pr[0]
            aw: FArr | None = None
            for i, df in inv:
                sel = np.flatnonzero((xw >= F32(df.x_min_m)) & (xw <= F32(df.x_max_m)))
                if sel.size == 0:
                    continue
                if aw is None:
                    aw = self._wall_angle(pr[1], pr[2])
                sel = sel[df.contains(xw[sel], aw[sel])]
                if sel.size == 0:
                    continue
                region, alb, spec = self._invert_defect(df, pr[:, sel], aw[sel], fp_w[sel])
                sub = sel[region]
                if sub.size == 0:
                    continue
                e = self._irradiance(pr[:, sub], up, light) * F32(1.0 / math.pi)
                rad_water[:, sub] = alb[:, region] * e + spec[region] * refl[:, sub]
                mask[ir[sub]] = i + 1
                surface[ir[sub]] = SURF_INVERT_DEFECT
                depth_true[ir[sub]] = trw[sub] - F32(0.01)

    # -- light ---------------------------------------------------------------------------------
    def _lights(
        self,
        lights: LightState,
        flood_S: NDArray[np.float64] | None,
        insp_S: NDArray[np.float64] | None,
        insp_dir: NDArray[np.float64] | None,
    ) -> list[tuple[FArr, FArr, float, float]]:
        """(position, beam axis, intensity, beam exponent) of each light that is on."""
        cfg = self.scene.config.lighting
        out = []
        if lights.flood and flood_S is not None and cfg.flood_w > 0:
            pos = np.asarray(flood_S, np.float32)
            out.append((pos, np.array([1, 0, 0], np.float32), float(cfg.flood_w), 1.0))
        if (
            lights.inspection > 0
            and insp_S is not None
            and insp_dir is not None
            and cfg.inspection_w > 0
        ):
            ax = np.asarray(insp_dir, np.float32)
            ax = ax / np.linalg.norm(ax)
            # A narrow beam (half power at ~25 deg) that puts more light on the target.
            inten = 3.0 * cfg.inspection_w * lights.inspection
            out.append((np.asarray(insp_S, np.float32), ax, float(inten), 7.0))
        return out

    def _ambient(self, x: FArr) -> FArr:
        """Daylight from the portals, decaying inwards, over a near-zero floor (a 5 cm table:
        the profile is smooth)."""
        idx = np.clip(x * F32(20.0), 0, self._ambient_lut.shape[0] - 1).astype(np.intp)
        return self._ambient_lut[idx]

    def _irradiance(self, P: FArr, n: FArr, light: list[tuple[FArr, FArr, float, float]]) -> FArr:
        """Irradiance (M,) at points P (3, M) with normals n (3, M) or (3,)."""
        E = self._ambient(P[0])
        for pos, axis, inten, k in light:
            vx = pos[0] - P[0]
            vy = pos[1] - P[1]
            vz = pos[2] - P[2]
            d2 = vx * vx + vy * vy + vz * vz + F32(1e-4)
            inv = F32(1.0) / np.sqrt(d2)
            if n.ndim == 1:
                cos_n = vx * n[0] + vy * n[1] + vz * n[2]
            else:
                cos_n = vx * n[0] + vy * n[1] + vz * n[2]
            cos_n *= inv
            np.maximum(cos_n, 0, out=cos_n)
            beam = -(vx * axis[0] + vy * axis[1] + vz * axis[2]) * inv
            np.maximum(beam, 0, out=beam)
            if k != 1.0:
                beam **= F32(k)
            beam += F32(0.03)  # a little spill behind the lamp
            beam *= cos_n
            beam *= F32(inten) / d2
            E += beam
        return E

    def _glints(
        self, P: FArr, view: FArr, n: FArr, light: list[tuple[FArr, FArr, float, float]]
    ) -> FArr:
        """Specular glints (M,) of the lights on the rippled water (Blinn-Phong)."""
        out = np.zeros(P.shape[1], np.float32)
        for pos, _axis, inten, _k in light:
            nh, d2 = _half_vector_cos(pos, P, view, n)
            hot = np.flatnonzero(nh > F32(0.95))  # 0.95^120 < 0.3 %: the rest stays dark
            if hot.size:
                out[hot] += F32(0.6 * inten) * nh[hot] ** F32(120) / d2[hot]
        return out

    def _outside_radiance(self) -> FArr:
        """Daylight seen through a portal: bright, slightly green-grey (3,)."""
        amb = self.scene.config.lighting.portal_ambient
        return np.array([0.55, 0.6, 0.5], dtype=np.float32) * F32(4.0 * amb)

    # -- wall shading --------------------------------------------------------------------------
    def _shade_wall(
        self,
        P: FArr,
        V: FArr,
        fp_scale: FArr,
        light: list[tuple[FArr, FArr, float, float]],
        n_direct: int,
    ) -> tuple[FArr, NDArray[np.int16], FArr]:
        """Radiance (3, M), defect id (M,) and displaced position (3, M) of wall points P
        (3, M) hit by unit view rays V (3, M); ``fp_scale`` (M,) is ray length / focal length
        (m per px at normal incidence). Stages: where each point lies and how much wall a
        pixel covers, the base texture, the section's material, seams and the wet line, the
        albedo, the defects, the bumped normal and the displaced position, the light."""
        w = self._wall_points(P, V, fp_scale)
        self._wall_texture(w)
        sections = self._wall_materials(w)
        self._wall_seams_and_water(w)
        albedo = self._wall_albedo(w, sections)
        ids = self._wall_defects(w, albedo)
        n = self._wall_normals(w)
        P_disp = self._wall_displace(w, ids)
        rad = self._wall_radiance(w, P_disp, n, albedo, light)
        return rad, ids, P_disp

    def _wall_points(self, P: FArr, V: FArr, fp_scale: FArr) -> _WallPoints:
        """Wall coordinates of the points, their footprints and the section each lies in."""
        sc = self.scene
        c = sc.circle_S
        M = P.shape[1]
        # Inward normal n_in = (0, sin a, -cos a); tangent of increasing angle (0, -cos a, -sin a).
        sin_a = (P[1] - F32(c.center_y_m)) * F32(-1.0 / sc.radius_m)
        cos_a = (P[2] - F32(c.center_z_m)) * F32(1.0 / sc.radius_m)
        ang = np.arctan2(sin_a, cos_a)
        ang[ang < 0] += F32(TWO_PI)
        cos_inc = np.abs(V[1] * sin_a - V[2] * cos_a)
        cos_inc += F32(0.02)
        fp = fp_scale / cos_inc  # footprint along the wall, metres per pixel (the long axis)
        if self._bounds.size:
            mat = np.searchsorted(self._bounds, P[0], side="right")  # intp: a gather index
        else:
            mat = np.zeros(M, np.intp)
        return _WallPoints(
            P=P,
            V=V,
            x=P[0],
            ang=ang,
            s=ang * F32(sc.radius_m),
            sin_a=sin_a,
            cos_a=cos_a,
            cos_inc=cos_inc,
            fp=fp,
            mat=mat,
            h=np.zeros(M, np.float32),
            hx=np.zeros(M, np.float32),
            hs=np.zeros(M, np.float32),
            rough=np.full(M, 0.3, np.float32),
            spec=np.zeros(M, np.float32),
        )

    def _wall_texture(self, w: _WallPoints) -> None:
        """Blotches, the fine grain (only where a pixel resolves it: close-ups, the near wall)
        and the scalar shade factor they give."""
        M = w.x.shape[0]
        w.blot, w.edge = self.macro.sample(w.x, w.s, w.fp, (0, 1))
        w.grain = np.full(M, 0.5, np.float32)
        w.gx = np.zeros(M, np.float32)
        w.gs = np.zeros(M, np.float32)
        close = np.flatnonzero(w.fp < F32(0.0025))
        if close.size == M:
            w.grain, w.gx, w.gs = self.micro.sample(w.x, w.s, w.fp)
        elif close.size:
            w.grain[close], w.gx[close], w.gs[close] = self.micro.sample(
                w.x[close], w.s[close], w.fp[close]
            )
        # Scalar shade factor first (cheap), coloured albedo once after it.
        f = w.blot * F32(0.9)
        f += F32(0.55)
        f *= w.grain * F32(0.3) + F32(0.85)
        w.f = f

    def _wall_materials(self, w: _WallPoints) -> list[Any]:
        """Corrugations, masonry courses, concrete streaks and joints, per section. Returns
        each section's selection (a slice when one section covers every point)."""
        M = w.x.shape[0]
        x, ang, s, fp, f, h, hx = w.x, w.ang, w.s, w.fp, w.f, w.h, w.hx
        sections: list[Any] = []
        for k, sec in enumerate(self._sections):
            sel: Any = np.flatnonzero(w.mat == k) if len(self._sections) > 1 else None
            if sel is not None and sel.size == M:
                sel = None
            if sel is None:
                sel = slice(None)  # the whole chunk: views, no gathers
            elif sel.size == 0:
                sections.append(sel)
                continue
            sections.append(sel)
            cfg = sec.config
            xs = x[sel]
            fps = fp[sel]
            if sec.material == "corrugated_metal":
                cg = cfg.corrugation
                kk = F32(TWO_PI / cg.pitch_m)
                # Corrugations finer than ~a third of a pixel average out: skip them there.
                res = np.flatnonzero(fps < F32(3.0) / kk)
                if res.size:
                    idx = res if isinstance(sel, slice) else sel[res]
                    fr = fps[res]
                    phase = xs[res] * kk
                    if cg.form == "helical":
                        phase -= ang[idx]
                    amp = F32(cg.depth_m / 2)
                    filt = np.exp(F32(-0.5) * (fr * kk) ** 2)
                    sp = np.sin(phase)
                    h[idx] += amp * sp
                    hx[idx] += (F32(0.6) * amp * kk) * np.cos(phase) * filt
                    # Dirt collects in the valleys (outward bulges seen from inside).
                    f[idx] *= F32(1.0) - F32(0.18) * sp * filt
                w.rough[sel] = 0.15
            elif sec.material == "stone_masonry":
                bl, ch = cfg.block_m
                course = np.floor(s[sel] / F32(ch))
                xo = xs + (course % 2) * F32(bl / 2)
                col = np.floor(xo / F32(bl))
                dxm = xo - col * F32(bl)
                dsm = s[sel] - course * F32(ch)
                dist = np.minimum(np.minimum(dxm, F32(bl) - dxm), np.minimum(dsm, F32(ch) - dsm))
                mw = F32(0.012)
                mortar = np.clip((mw + fps * F32(0.5) - dist) / np.maximum(fps, mw), 0, 1)
                var = F32(0.75) + F32(0.5) * _hash2(course, col)
                f[sel] *= var * (1 - mortar) + F32(0.45) * mortar  # recessed, shadowed joints
                h[sel] += F32(0.01) * mortar
                w.rough[sel] = 0.6
            else:
                # Concrete: leaching streaks running down the wall from the crown.
                (st,) = self.macro.sample(xs * F32(4.0), s[sel] * F32(0.35), fps, (4,))
                f[sel] *= F32(0.75) + F32(0.5) * st
                w.rough[sel] = 0.45
            if cfg.joint_spacing_m:
                sp_j = F32(cfg.joint_spacing_m)
                r = np.mod(xs - F32(sec.x_start_m), sp_j)
                dist = np.minimum(r, sp_j - r)
                wj = F32(0.012 if sec.material == "concrete" else 0.05)
                near = np.flatnonzero(dist < wj + fps)
                if near.size:
                    nidx = near if isinstance(sel, slice) else sel[near]
                    fn = fps[near]
                    a = np.clip(
                        (wj * F32(0.5) + fn * F32(0.5) - dist[near]) / np.maximum(fn, wj), 0, 1
                    )
                    dark = F32(0.55 if sec.material == "concrete" else 0.8)
                    f[nidx] *= F32(1.0) - (F32(1.0) - dark) * a
                    h[nidx] += F32(0.008) * a
        return sections

    def _wall_seams_and_water(self, w: _WallPoints) -> None:
        """Junction seams between sections (open, dark gaps) and the wet band just above the
        standing water (dark and glossy)."""
        sc = self.scene
        x, fp, f = w.x, w.fp, w.f
        gap = F32(max(sc.config.junction_gap_m, 1e-3))
        for xj in sc.junctions_x_m:
            dist = np.abs(x - F32(xj))
            near = np.flatnonzero(dist < gap + fp)
            if near.size:
                fn = fp[near]
                a = np.clip(
                    (gap * F32(0.5) + fn * F32(0.5) - dist[near]) / np.maximum(fn, gap), 0, 1
                )
                f[near] *= F32(1.0) - F32(0.85) * a
        if sc.config.water.depth_m > 0:
            wet = np.flatnonzero(w.P[2] < F32(sc.water_z_m + 0.06))
            if wet.size:
                hgt = (w.P[2, wet] - F32(sc.water_z_m)) * F32(1.0 / 0.06)
                wt = F32(1.0) - smooth(0.3, 1.0, hgt + F32(0.25) * (w.edge[wet] - F32(0.5)))
                f[wet] *= F32(1.0) - F32(0.55) * wt
                w.spec[wet] = F32(0.25) * wt

    def _wall_albedo(self, w: _WallPoints, sections: list[Any]) -> FArr:
        """Linear-RGB albedo (3, M): the shade factor times each section's colour."""
        M = w.x.shape[0]
        whole = [k for k, sl in enumerate(sections) if isinstance(sl, slice)]
        albedo = np.empty((3, M), np.float32)
        if whole:  # one section covers the chunk
            row = self._rows[whole[0]]
            for i in range(3):
                np.multiply(w.f, row[i], out=albedo[i])
        else:
            tab = np.stack(self._rows)  # (sections, 3)
            for i in range(3):
                np.multiply(w.f, tab[w.mat, i], out=albedo[i])
        return albedo

    def _wall_defects(self, w: _WallPoints, albedo: FArr) -> NDArray[np.int16]:
        """Paint the wall defects in view, in scene order (later ones draw over earlier ones);
        the defect id of every point (0 = none, i + 1 = ``scene.defects[i]``)."""
        sc = self.scene
        x, ang = w.x, w.ang
        M = x.shape[0]
        ids = np.zeros(M, np.int16)
        xmin, xmax = (float(x.min()), float(x.max())) if M else (0.0, 0.0)
        for i, df in enumerate(sc.defects):
            if df.kind in INVERT_KINDS or df.x_max_m < xmin or df.x_min_m > xmax:
                continue
            dsel = np.flatnonzero((x >= F32(df.x_min_m)) & (x <= F32(df.x_max_m)))
            if dsel.size == 0:
                continue
            dsel = dsel[df.contains(x[dsel], ang[dsel])]
            if dsel.size == 0:
                continue
            region = self._wall_defect(df, dsel, w, albedo)
            ids[dsel[region]] = i + 1
        return ids

    def _wall_normals(self, w: _WallPoints) -> FArr:
        """Unit normals (3, M): the inward normal perturbed by the displacement's gradient and
        the fine grain's bump (faded out where a pixel covers many grains)."""
        hx, hs = w.hx, w.hs
        close = np.flatnonzero(w.fp < F32(0.004))
        if close.size:
            wgt = w.rough[close] * F32(0.004) * smooth(0.0005, 0.004, F32(0.0045) - w.fp[close])
            hx[close] += wgt * w.gx[close]
            hs[close] += wgt * w.gs[close]
        # Perturbed normal n = n_in + hx e_x + hs e_theta.
        inv_len = F32(1.0) / np.sqrt(hx * hx + F32(1.0) + hs * hs)
        n = np.empty((3, hx.shape[0]), np.float32)
        np.multiply(hx, inv_len, out=n[0])
        n[1] = (w.sin_a - hs * w.cos_a) * inv_len
        n[2] = (-w.cos_a - hs * w.sin_a) * inv_len
        return n

    def _wall_displace(self, w: _WallPoints, ids: NDArray[np.int16]) -> FArr:
        """Displaced positions (3, M), first order: each point slides along its view ray by
        h / cos(incidence). Untags points whose displaced position leaves their defect."""
        P, V, h = w.P, w.V, w.h
        M = P.shape[1]
        P_disp: NDArray[Any] = P
        big = np.flatnonzero(np.abs(h) > 2e-4)
        if big.size:
            if big.size > M // 4:  # dense ops beat gathers when most points move
                step = h / np.maximum(w.cos_inc, F32(0.05))
                P_disp = V * step
                P_disp += P
            else:
                P_disp = P.copy()
                step = h[big] / np.maximum(w.cos_inc[big], F32(0.05))
                P_disp[:, big] += V[:, big] * step
            # Keep the truth mask consistent with the displaced geometry: a pixel belongs to a
            # defect only if its displaced point still lies inside the defect's extent.
            tagged = big[ids[big] > 0]
            if tagged.size:
                xd = P_disp[0, tagged]
                ad = self._wall_angle(P_disp[1, tagged], P_disp[2, tagged])
                for i in np.unique(ids[tagged]):
                    m = ids[tagged] == i
                    ok = self.scene.defects[int(i) - 1].contains(xd[m], ad[m])
                    ids[tagged[m][~ok]] = 0
        return P_disp

    def _wall_radiance(
        self,
        w: _WallPoints,
        P_disp: FArr,
        n: FArr,
        albedo: FArr,
        light: list[tuple[FArr, FArr, float, float]],
    ) -> FArr:
        """Outgoing radiance (3, M): Lambert under every light, glossy highlights (Blinn-Phong)
        where the surface is wet."""
        E = self._irradiance(P_disp, n, light)
        E *= F32(1.0 / math.pi)
        albedo *= E
        rad = albedo
        if light:
            spec = w.spec
            gl = np.flatnonzero(spec > 0.02)
            if gl.size:
                Pg, Vg, ng = P_disp[:, gl], w.V[:, gl], n[:, gl]
                for pos, _axis, inten, _k in light:
                    nh, d2 = _half_vector_cos(pos, Pg, Vg, ng)
                    np.maximum(nh, 0, out=nh)
                    rad[:, gl] += spec[gl] * F32(inten) * nh ** F32(40) / d2
        return rad

    def _wall_defect(
        self, df: Defect, sel: NDArray[np.intp], w: _WallPoints, albedo: FArr
    ) -> Region:
        """Paint one wall defect onto the points ``sel`` inside its extent with its look
        (``sim/looks.py``; in place, albedo is (3, M)). Returns the region (len(sel),) that
        belongs to the defect (its truth mask)."""
        Rw = self.scene.radius_m
        half_x = F32(max(0.5 * (df.x_max_m - df.x_min_m), 1e-3))
        half_s = F32(max(0.5 * df.angle_span_rad * Rw, 1e-3))
        rel = np.mod(w.ang[sel] - F32(df.angle_start_rad), F32(TWO_PI))
        patch = Patch(
            df=df,
            sel=sel,
            x_all=w.x,
            s_all=w.s,
            radius_m=Rw,
            half_x=half_x,
            half_s=half_s,
            u=(w.x[sel] - F32(df.x_center_m)) / half_x,
            v=(rel * F32(Rw) - half_s) / half_s,  # -1 at angle_start, +1 at angle_end
            rel=rel,
            edge=w.edge[sel] - F32(0.5),
            grain=w.grain[sel],
            fps=w.fp[sel],
            sev=F32(0.6 + 0.1 * df.severity),
            A=albedo[:, sel],
            h=w.h,
            hx=w.hx,
            hs=w.hs,
            rough=w.rough,
            spec=w.spec,
            macro=self.macro,
        )
        region = WALL_LOOKS[self._looks[df.id]](patch)
        albedo[:, sel] = patch.A
        return np.asarray(region, dtype=bool)

    def _invert_defect(
        self, df: Defect, p: FArr, ang: FArr, fp: FArr
    ) -> tuple[NDArray[np.bool_], FArr, FArr]:
        """Region (m,), albedo (3, m) and specular weight (m,) of ice or debris on the water at
        points p (3, m), painted with the defect's look (``sim/looks.py``)."""
        q = invert_patch(df, p, ang, fp, self.scene.radius_m, self.macro, self.micro)
        region, alb, spec = INVERT_LOOKS[self._looks[df.id]](q)
        return region, alb.astype(np.float32, copy=False), spec

    # -- camera --------------------------------------------------------------------------------
    def _expose(
        self,
        radiance: FArr,
        px: _Pixels,
        cm: CameraModel,
        noise_key: tuple[Any, ...] | None,
        N: int,
    ) -> tuple[NDArray[np.uint8], float, FArr]:
        """Auto exposure, vignetting, shot + read noise, sRGB: uint8 (N, 3), the gain and the
        exposed linear level (N,) (what the stereo matcher sees). ``radiance`` is (3, N)."""
        vig = px.vignette if cm.vignetting == 1.0 else px.vignette ** F32(cm.vignetting)
        step = max(1, N // 20000)
        luma = radiance[:, ::step].mean(axis=0) * vig[::step]
        p99 = float(np.percentile(luma, 99.0)) if luma.size else 0.0
        gain = float(np.clip(cm.target_level / max(p99, 1e-9), cm.min_gain, cm.max_gain))
        g = rng_for(self.seed, *noise_key) if noise_key is not None else None
        rgb = np.empty((N, 3), np.uint8)
        level = px.level
        lut = self._gamma_lut
        q = np.empty((3, min(N, self.chunk_px)), np.intp)  # intp: fast gathers
        for a in range(0, N, self.chunk_px):
            sl = slice(a, min(N, a + self.chunk_px))
            n = sl.stop - sl.start
            img = radiance[:, sl] * (vig[sl] * F32(gain))
            lv = img[0] + img[1]
            lv += img[2]
            lv *= F32(1.0 / 3.0)
            level[sl] = lv
            if g is not None:
                sigma = np.sqrt(np.maximum(lv, 0) * F32(cm.shot_noise) + F32(cm.read_noise**2))
                nl = g.standard_normal(n, dtype=np.float32)
                nl *= sigma
                img += nl
                # Weaker chroma noise (demosaicing smooths it): shifted copies of the same draw.
                img[0] += F32(0.4) * np.roll(nl, 7)
                img[2] += F32(0.4) * np.roll(nl, -13)
            img *= F32(4095.0)
            np.clip(img, 0, 4095, out=img)
            qq = q[:, :n]
            np.copyto(qq, img, casting="unsafe")
            out = rgb[sl]
            for i in range(3):
                out[:, i] = lut[qq[i]]
        return rgb, gain, level

    def _stereo_depth(
        self,
        depth_true: FArr,
        surface: NDArray[np.uint8],
        level: FArr,
        camera: PinholeCamera,
        dm: DepthModel,
        noise_key: tuple[Any, ...] | None,
    ) -> FArr:
        z = depth_true.copy()
        if noise_key is not None and dm.k_per_m > 0:
            g = rng_for(self.seed, *noise_key, "depth")
            b = max(1, dm.block_px)
            H, W = camera.height, camera.width
            hb, wb = -(-H // b), -(-W // b)
            coarse = g.standard_normal((hb, wb), dtype=np.float32)
            blk = np.repeat(np.repeat(coarse, b, axis=0)[:H], b, axis=1)[:, :W].reshape(-1)
            # Finer speckle over 2 x 2 pixels (a quarter of the draws of per-pixel noise).
            h2, w2 = -(-H // 2), -(-W // 2)
            fine2 = g.standard_normal((h2, w2), dtype=np.float32)
            fine = np.repeat(np.repeat(fine2, 2, axis=0)[:H], 2, axis=1)[:, :W].reshape(-1)
            n = F32(0.85) * blk + F32(0.5) * fine
            z = z + F32(dm.k_per_m) * z * z * n
        with np.errstate(invalid="ignore"):
            bad = (
                (surface == SURF_WATER)
                | (surface == SURF_NONE)
                | (level < F32(dm.min_level))
                | ~(z >= F32(dm.range_m[0]))
                | (z > F32(dm.range_m[1]))
            )
        z[bad] = np.nan
        return z
