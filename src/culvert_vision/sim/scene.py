"""The simulated culvert: scene files (YAML, validated), the runtime :class:`Scene` with its
ground-truth defects, and a seeded generator of random scenes.

Geometry: the culvert is a horizontal cylinder along +x_S. The CCF origin is the robot's gimbal
rotation centre at mission start, on the entrance portal plane (x_S = 0). The robot stands on the
invert, so the culvert's axis lies at ``z = radius - gimbal_height_above_invert_m`` and at
``y = -lateral_offset_m`` (the robot is offset to the left, +y, by ``lateral_offset_m``).

Defect extents are given in the file as an axial range (m) and a clock range (hours, read
clockwise looking along +x from ``clock[0]`` to ``clock[1]``: ``[11, 1]`` spans the crown).
At run time they are wall angles (rad, 0 at the crown, clockwise looking along +x):
``angle_start_rad`` in [0, 2 pi) and ``angle_end_rad >= angle_start_rad`` (it exceeds 2 pi when
the patch wraps past the crown).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from culvert_vision.config.loader import ConfigError, load_model, packaged_config_path, validate
from culvert_vision.core.defects import INVERT_KINDS as INVERT_KINDS  # the sim's importers'
from culvert_vision.core.defects import SIM_KINDS, VOCABULARY, WIDTH_KINDS
from culvert_vision.core.kinds import Observation
from culvert_vision.geometry.culvert import CulvertCircle, format_clock
from culvert_vision.seeding import rng_for
from culvert_vision.sim.aging import ProgressionConfig

TWO_PI = 2.0 * math.pi

#: The kinds a scene may hold: the vocabulary's rows with a simulator look (``core.defects``).
if TYPE_CHECKING:
    DefectKind = str
else:
    DefectKind = Literal[SIM_KINDS]
DEFECT_KINDS: tuple[str, ...] = SIM_KINDS

#: How an inspector (and the sim-oracle) names each kind, first words of a rationale.
KIND_PHRASES: dict[str, str] = {k.name: k.phrase for k in VOCABULARY if k.sim_look}

Material = Literal["corrugated_metal", "concrete", "stone_masonry"]
ProfileShape = Literal["dome", "flat", "rough", "step", "groove"]

#: Depth profile a kind gets when the file gives none (positive depth: material lost, the
#: surface recedes away from the axis; negative: it protrudes into the culvert).
#: Kinds of joints (those drawn with a physical width are core.defects.WIDTH_KINDS).
JOINT_KINDS: frozenset[str] = frozenset({"joint_separation", "joint_offset"})
#: Full width of a joint's open gap as a fraction of the joint's axial extent (the look the
#: scenes were drawn with before widths were physical).
JOINT_GAP_FRACTION: dict[str, float] = {"joint_separation": 0.6, "joint_offset": 0.3}


def default_width_mm(kind: str, severity: int, x_extent_m: float) -> float | None:
    """Crack width (0.8 mm per severity step) or joint gap (a fixed share of the extent)."""
    if kind == "cracking":
        return round(0.8 * severity, 3)
    if kind in JOINT_GAP_FRACTION:
        return round(JOINT_GAP_FRACTION[kind] * x_extent_m * 1000.0, 3)
    return None


DEFAULT_PROFILES: dict[str, tuple[str, float]] = {
    "corrosion_section_loss": ("rough", 0.004),
    "spalling": ("rough", 0.025),
    "joint_separation": ("groove", 0.04),
    "joint_offset": ("step", 0.03),
    "deformation": ("dome", -0.06),
    "debris_invert": ("rough", -0.08),
    "ice_invert": ("flat", -0.02),
}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CulvertConfig(_Strict):
    length_m: float = Field(default=66.0, gt=0, le=2000)
    diameter_m: float = Field(default=1.2, gt=0.2, le=10)
    #: Where an inspection leaves: the portal at the far end, or back out of the entrance (a
    #: culvert under a canal is mostly entered and left by one portal). None: "far".
    exit: Literal["far", "entrance"] | None = None


class RobotPoseConfig(_Strict):
    gimbal_height_above_invert_m: float = Field(default=0.65, gt=0)
    lateral_offset_m: float = 0.0  # + is left (+y) of the culvert axis
    #: Where the robot truly starts (m along the culvert) while its odometry reads 0: "the
    #: robot believes it is at x - offset" (another start point than an earlier run's).
    odometry_offset_m: float = Field(default=0.0, ge=-5.0, le=5.0)
    #: Odometry reads this fraction long (0.005: 0.5 % more than walked).
    odometry_scale_error: float = Field(default=0.0, gt=-0.2, lt=0.2)


class CorrugationConfig(_Strict):
    pitch_m: float = Field(default=0.068, gt=0.005, le=0.5)
    depth_m: float = Field(default=0.013, ge=0, le=0.1)  # crest to valley
    form: Literal["annular", "helical"] = "annular"


class SectionConfig(_Strict):
    """A stretch of barrel of one material, ``x_m = [start, end]`` along the culvert."""

    x_m: tuple[float, float]
    material: Material
    corrugation: CorrugationConfig = CorrugationConfig()  # used by corrugated_metal only
    joint_spacing_m: float | None = Field(default=None, gt=0.1)  # concrete pipe joints, metal seams
    block_m: tuple[float, float] = (0.45, 0.30)  # masonry block length along x, course height
    tint: tuple[float, float, float] | None = None  # albedo override (linear RGB, 0-1)
    note: str = ""

    @model_validator(mode="after")
    def _ordered(self) -> SectionConfig:
        if not self.x_m[0] < self.x_m[1]:
            raise ValueError(f"x_m must be [start, end] with start < end, got {list(self.x_m)}")
        return self


class WaterConfig(_Strict):
    depth_m: float = Field(default=0.203, ge=0)  # 8 in
    ripple: float = Field(default=0.03, ge=0, le=0.3)  # slope amplitude of the surface
    albedo: tuple[float, float, float] = (0.025, 0.022, 0.015)  # murky water's diffuse colour


class LightingConfig(_Strict):
    portal_ambient: float = Field(default=0.6, ge=0)  # daylight irradiance at a portal plane
    ambient_decay_m: float = Field(default=2.5, gt=0)
    ambient_floor: float = Field(default=0.0005, ge=0)  # deep inside: near zero
    flood_w: float = Field(default=50.0, ge=0)
    inspection_w: float = Field(default=20.0, ge=0)


class DepthProfileConfig(_Strict):
    shape: ProfileShape
    depth_m: float = Field(ge=-0.5, le=0.5)  # + recess (material lost), - protrusion


class DefectConfig(_Strict):
    id: str = Field(min_length=1)
    kind: DefectKind
    x_m: tuple[float, float]
    clock: tuple[float, float]  # hours, clockwise looking along +x from clock[0] to clock[1]
    severity: int = Field(default=3, ge=1, le=5)  # PACP-style grade, 5 = most severe
    depth_profile: DepthProfileConfig | None = None
    #: Crack width or joint gap (mm) as drawn on the wall; the default follows the severity
    #: (cracks) or the extent (joints), see :func:`default_width_mm`.
    width_mm: float | None = Field(default=None, gt=0, le=500)
    #: Depth of material lost (spalls, section loss) or of the step/deflection (mm); sets the
    #: depth profile when the file gives none.
    depth_mm: float | None = Field(default=None, gt=0, le=500)
    #: The defect's AASHTO condition state (1 good .. 4 severe) when the scene states it; else
    #: the evaluation derives it from the true dimensions and observations by the thresholds.
    condition_state: int | None = Field(default=None, ge=1, le=4)
    observations: list[Observation] = []
    #: Cracks only: "network" (boundaries of a noise field opened in a blob, the default) or
    #: "line" (one crack along the extent's longer side, wandering gently: its true length
    #: is known, ``Defect.crack_length_m``).
    pattern: Literal["network", "line"] = "network"
    note: str = ""

    @model_validator(mode="after")
    def _check(self) -> DefectConfig:
        if not self.x_m[0] < self.x_m[1]:
            raise ValueError(f"x_m must be [start, end] with start < end, got {list(self.x_m)}")
        for h in self.clock:
            if not 0.0 <= h <= 12.0:
                raise ValueError(f"clock hours must be in [0, 12], got {list(self.clock)}")
        if math.isclose(self.clock[0] % 12, self.clock[1] % 12):
            raise ValueError(f"clock range {list(self.clock)} is empty; give [start, end] hours")
        if self.width_mm is not None and self.kind not in WIDTH_KINDS:
            raise ValueError(
                f"width_mm applies to {', '.join(sorted(WIDTH_KINDS))}, not to {self.kind}; "
                "remove it or use depth_mm"
            )
        if self.pattern != "network" and self.kind != "cracking":
            raise ValueError(f"pattern applies to cracking only, not to {self.kind}")
        too_wide = self.width_mm is not None and self.width_mm / 1000 > self.x_m[1] - self.x_m[0]
        if self.kind in JOINT_KINDS and too_wide:
            raise ValueError(
                f"width_mm {self.width_mm} is wider than the joint's extent x_m "
                f"{list(self.x_m)}; widen x_m or narrow the gap"
            )
        return self


class SiteConfig(_Strict):
    """Where the culvert is on the earth: the entrance portal (x = 0) in WGS 84 and the
    barrel's azimuth (degrees clockwise from true north, along +x). Used by GeoJSON exports."""

    portal_lat_deg: float = Field(ge=-90, le=90)
    portal_lon_deg: float = Field(ge=-180, le=180)
    azimuth_deg: float = Field(ge=0, lt=360)
    structure_id: str = ""
    note: str = ""


class SceneConfig(_Strict):
    """A scene file. Lengths in metres, clock positions in hours (12 = crown, 3 = right wall
    looking along +x)."""

    name: str = Field(min_length=1)
    description: str = ""
    culvert: CulvertConfig = CulvertConfig()
    robot: RobotPoseConfig = RobotPoseConfig()
    sections: list[SectionConfig] = Field(min_length=1)
    junction_gap_m: float = Field(default=0.02, ge=0, le=0.5)  # seam between sections
    water: WaterConfig = WaterConfig()
    lighting: LightingConfig = LightingConfig()
    site: SiteConfig | None = None
    #: Seed of the wall's texture (None: the mission's seed). An aged scene keeps the texture
    #: of the culvert it ages, so a revisit sees the same wall whatever seed it flies.
    texture_seed: int | None = None
    #: What the scene was aged from (``sim age``): source scene, months, seed.
    aged_from: dict[str, Any] | None = None
    #: How the defects change with time (``sim age``): per-defect rates, repaired, new.
    progression: ProgressionConfig | None = None
    defects: list[DefectConfig] = []

    @model_validator(mode="after")
    def _check(self) -> SceneConfig:
        L = self.culvert.length_m
        secs = sorted(self.sections, key=lambda s: s.x_m[0])
        if abs(secs[0].x_m[0]) > 1e-9 or abs(secs[-1].x_m[1] - L) > 1e-9:
            raise ValueError(f"sections must cover the culvert from 0 to length_m = {L} m")
        for a, b in itertools.pairwise(secs):
            if abs(a.x_m[1] - b.x_m[0]) > 1e-9:
                raise ValueError(f"sections must be contiguous: {list(a.x_m)} then {list(b.x_m)}")
        if self.water.depth_m >= self.culvert.diameter_m:
            raise ValueError("water.depth_m must be below the culvert's diameter")
        if self.robot.gimbal_height_above_invert_m >= self.culvert.diameter_m:
            raise ValueError("robot.gimbal_height_above_invert_m must be below the diameter")
        r = self.culvert.diameter_m / 2
        if abs(self.robot.lateral_offset_m) >= 0.8 * r:
            raise ValueError("robot.lateral_offset_m must keep the robot well inside the culvert")
        ids = [d.id for d in self.defects]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"defect ids must be unique, repeated: {dup}")
        for d in self.defects:
            if d.x_m[0] < 0 or d.x_m[1] > L:
                raise ValueError(
                    f"defect {d.id}: x_m {list(d.x_m)} lies outside the culvert (0-{L} m)"
                )
        return self


# -- runtime ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Defect:
    """A ground-truth defect on the wall (or the invert) of a scene."""

    id: str
    kind: str
    x_min_m: float
    x_max_m: float
    angle_start_rad: float  # [0, 2 pi)
    angle_end_rad: float  # >= angle_start_rad, may exceed 2 pi (wraps past the crown)
    severity: int
    profile_shape: str | None = None
    profile_depth_m: float = 0.0
    note: str = ""
    width_mm: float | None = None  # crack width / joint gap as drawn
    depth_mm: float | None = None  # material lost, step or deflection
    condition_state: int | None = None  # as stated by the scene (None: derived in the truth)
    observations: tuple[str, ...] = ()
    material: str | None = None  # of the section the defect lies in
    radius_m: float = 0.6  # of the culvert (for the arc length of the extent)
    pattern: str = "network"  # cracks: "network" or "line" (see DefectConfig)

    #: A line crack's wander: amplitude (share of the half-arc) and wavelengths per length.
    LINE_AMPLITUDE = 0.3
    LINE_WAVES = 2.5

    def line_centre(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A line crack's centreline at parameter t in [0, 1] (...): wall x (m) and arc s (m)
        from the extent's start angle. Along the extent's longer side."""
        t = np.asarray(t, dtype=np.float64)
        L = self.x_max_m - self.x_min_m
        H = self.angle_span_rad * self.radius_m
        wob = self.LINE_AMPLITUDE * np.sin(2 * np.pi * self.LINE_WAVES * t)
        if L >= H:
            return self.x_min_m + t * L, 0.5 * H * (1.0 + wob)
        return self.x_min_m + 0.5 * L * (1.0 + wob), t * H

    @property
    def crack_length_m(self) -> float | None:
        """True length of a line crack (its centreline's arc length), else None."""
        if self.kind != "cracking" or self.pattern != "line":
            return None
        x, s = self.line_centre(np.linspace(0.0, 1.0, 4001))
        return float(np.sum(np.hypot(np.diff(x), np.diff(s))))

    @property
    def x_center_m(self) -> float:
        return 0.5 * (self.x_min_m + self.x_max_m)

    @property
    def angle_center_rad(self) -> float:
        return (0.5 * (self.angle_start_rad + self.angle_end_rad)) % TWO_PI

    @property
    def angle_span_rad(self) -> float:
        return self.angle_end_rad - self.angle_start_rad

    @property
    def clock_start(self) -> float:
        return _angle_to_clock(self.angle_start_rad)

    @property
    def clock_end(self) -> float:
        return _angle_to_clock(self.angle_end_rad)

    @property
    def clock_center(self) -> float:
        return _angle_to_clock(self.angle_center_rad)

    @property
    def phrase(self) -> str:
        return KIND_PHRASES[self.kind]

    def contains(
        self, x_m: ArrayLike, angle_rad: ArrayLike, margin_rad: float = 0.0
    ) -> NDArray[np.bool_]:
        """Whether wall points (x, angle) (...) lie inside the extent (wrap-aware)."""
        x = np.asarray(x_m)
        rel = np.mod(np.asarray(angle_rad) - self.angle_start_rad + margin_rad, TWO_PI)
        return (
            (x >= self.x_min_m)
            & (x <= self.x_max_m)
            & (rel <= self.angle_span_rad + 2 * margin_rad)
        )

    def truth(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "x_min_m": self.x_min_m,
            "x_max_m": self.x_max_m,
            "angle_start_rad": self.angle_start_rad,
            "angle_end_rad": self.angle_end_rad,
            "clock_start": self.clock_start,
            "clock_end": self.clock_end,
            "severity": self.severity,
            "material": self.material,
            "width_mm": self.width_mm,
            "depth_mm": self.depth_mm,
            "observations": list(self.observations),
            "pattern": self.pattern,
            "crack_length_m": self.crack_length_m,
            # As the scene states it; None: the evaluation derives it from the dimensions and
            # observations by the condition thresholds (``condition/evaluate.py``).
            "condition_state": self.condition_state,
        }


def _angle_to_clock(angle_rad: float) -> float:
    h = (angle_rad % TWO_PI) / TWO_PI * 12.0
    return 12.0 if h <= 1e-9 else h


@dataclass(frozen=True)
class Section:
    x_start_m: float
    x_end_m: float
    material: str
    config: SectionConfig


@dataclass(frozen=True)
class Scene:
    """A culvert with its ground truth, in the CCF of a robot starting at the entrance portal."""

    name: str
    config: SceneConfig
    circle_S: CulvertCircle
    sections: tuple[Section, ...]
    defects: tuple[Defect, ...]
    source: str | None = None

    @property
    def length_m(self) -> float:
        return self.config.culvert.length_m

    @property
    def radius_m(self) -> float:
        return self.circle_S.radius_m

    @property
    def invert_z_m(self) -> float:
        return self.circle_S.center_z_m - self.circle_S.radius_m

    @property
    def water_z_m(self) -> float:
        """Height (z_S) of the standing water's surface."""
        return self.invert_z_m + self.config.water.depth_m

    @property
    def junctions_x_m(self) -> tuple[float, ...]:
        """Axial positions where one section meets the next."""
        return tuple(s.x_start_m for s in self.sections[1:])

    def defect(self, defect_id: str) -> Defect:
        for d in self.defects:
            if d.id == defect_id:
                return d
        raise KeyError(f"scene {self.name!r} has no defect {defect_id!r}")

    def section_at(self, x_m: float) -> Section:
        for s in self.sections:
            if x_m < s.x_end_m:
                return s
        return self.sections[-1]


def scene_from_config(cfg: SceneConfig, source: str | None = None) -> Scene:
    r = cfg.culvert.diameter_m / 2
    circle = CulvertCircle(
        radius_m=r,
        center_y_m=-cfg.robot.lateral_offset_m,
        center_z_m=r - cfg.robot.gimbal_height_above_invert_m,
    )
    sections = tuple(
        Section(s.x_m[0], s.x_m[1], s.material, s)
        for s in sorted(cfg.sections, key=lambda s: s.x_m[0])
    )
    defects = []
    for d in cfg.defects:
        a0 = (d.clock[0] % 12.0) / 12.0 * TWO_PI
        span = ((d.clock[1] - d.clock[0]) % 12.0) / 12.0 * TWO_PI
        prof = d.depth_profile
        shape, depth = (
            (prof.shape, prof.depth_m) if prof else DEFAULT_PROFILES.get(d.kind, (None, 0.0))
        )
        if prof is None and d.depth_mm is not None and shape is not None:
            depth = math.copysign(d.depth_mm / 1000.0, depth or 1.0)
        width = (
            d.width_mm
            if d.width_mm is not None
            else default_width_mm(d.kind, d.severity, d.x_m[1] - d.x_m[0])
        )
        depth_mm = d.depth_mm if d.depth_mm is not None else (abs(depth) * 1000.0 or None)
        material = next(
            (
                s.material
                for s in sections
                if s.x_start_m <= 0.5 * (d.x_m[0] + d.x_m[1]) < s.x_end_m
            ),
            sections[-1].material,
        )
        defects.append(
            Defect(
                id=d.id,
                kind=d.kind,
                x_min_m=float(d.x_m[0]),
                x_max_m=float(d.x_m[1]),
                angle_start_rad=float(a0),
                angle_end_rad=float(a0 + span),
                severity=int(d.severity),
                profile_shape=shape,
                profile_depth_m=float(depth),
                note=d.note,
                width_mm=None if width is None else float(width),
                depth_mm=None if depth_mm is None else float(depth_mm),
                condition_state=d.condition_state,
                observations=tuple(d.observations),
                material=material,
                radius_m=r,
                pattern=d.pattern,
            )
        )
    return Scene(cfg.name, cfg, circle, sections, tuple(defects), source)


SHIPPED_SCENES: tuple[str, ...] = ("culvert-110", "smoke")


def list_scenes() -> list[str]:
    """Names of the scenes shipped with the package (``configs/scenes/*.yaml``)."""
    d = packaged_config_path("scenes")
    names = sorted(p.stem for p in Path(d).glob("*.yaml"))
    return names or list(SHIPPED_SCENES)


def scene_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scene name, or the path itself."""
    s = str(name_or_path)
    if s.endswith((".yaml", ".yml")) or "/" in s or Path(s).exists():
        return Path(s)
    p = packaged_config_path("scenes", f"{s}.yaml")
    if not p.exists():
        raise ConfigError(
            f"no shipped scene named {s!r}; shipped scenes: {', '.join(list_scenes())} "
            "(or give the path of a scene YAML file)"
        )
    return p


def load_scene(name_or_path: str | Path) -> Scene:
    """A shipped scene by name (``culvert-110``, ``smoke``) or a scene YAML file by path.

    Raises :class:`culvert_vision.config.ConfigError` naming the file and the bad key.
    """
    p = scene_path(name_or_path)
    return scene_from_config(load_model(p, SceneConfig), str(p))


def scene_from_dict(data: dict[str, Any], source: str = "<scene>") -> Scene:
    return scene_from_config(validate(data, SceneConfig, source), source)


def scene_truth(scene: Scene) -> dict[str, Any]:
    """The scene's ground truth as plain JSON-able data (written as a sim run's truth.json)."""
    c = scene.circle_S
    return {
        "scene": scene.name,
        "culvert": {
            "length_m": scene.length_m,
            "radius_m": c.radius_m,
            "center_y_m": c.center_y_m,
            "center_z_m": c.center_z_m,
        },
        "water_z_m": scene.water_z_m,
        "junctions_x_m": list(scene.junctions_x_m),
        "sections": [
            {"x_m": [s.x_start_m, s.x_end_m], "material": s.material} for s in scene.sections
        ],
        "site": None if scene.config.site is None else scene.config.site.model_dump(),
        "robot": {
            "odometry_offset_m": scene.config.robot.odometry_offset_m,
            "odometry_scale_error": scene.config.robot.odometry_scale_error,
        },
        "aged_from": scene.config.aged_from,
        "defects": [d.truth() for d in scene.defects],
    }


def describe_defect(d: Defect) -> str:
    """One line for listings: kind, where, severity."""
    return (
        f"{d.id}: {d.kind} at x {d.x_min_m:.2f}-{d.x_max_m:.2f} m, "
        f"{format_clock(d.clock_start)} to {format_clock(d.clock_end)}, severity {d.severity}"
    )


# -- random scenes -----------------------------------------------------------------------------

_WALL_KINDS_BY_MATERIAL: dict[str, tuple[str, ...]] = {
    "corrugated_metal": (
        "rust_staining",
        "corrosion_section_loss",
        "deformation",
        "seepage_wet_staining",
    ),
    "concrete": ("cracking", "spalling", "efflorescence", "seepage_wet_staining"),
    "stone_masonry": ("cracking", "efflorescence", "seepage_wet_staining", "spalling"),
}


def generate_scene_config(
    seed: int,
    *,
    length_m: float = 30.0,
    n_defects: int = 8,
    diameter_m: float = 1.2,
    water_depth_m: float = 0.203,
    name: str | None = None,
) -> SceneConfig:
    """A random but valid scene: a corrugated metal extension, a junction, an older concrete
    or masonry section, and ``n_defects`` defects placed where their kind occurs."""
    g = rng_for(seed, "sim", "generate-scene")
    j = float(np.round(g.uniform(0.25, 0.6) * length_m, 2))
    older: str = str(g.choice(["concrete", "stone_masonry"]))
    sections = [
        {"x_m": [0.0, j], "material": "corrugated_metal", "joint_spacing_m": 0.61 * 4},
        {
            "x_m": [j, length_m],
            "material": older,
            "joint_spacing_m": 2.44 if older == "concrete" else None,
        },
    ]
    defects: list[dict[str, Any]] = [
        {
            "id": "D01",
            "kind": "joint_offset",
            "x_m": [round(j - 0.08, 3), round(j + 0.12, 3)],
            "clock": [8.0, 4.0],
            "severity": 4,
            "note": "junction of the extension and the older section",
        }
    ]
    water_half = math.acos(max(-1.0, min(1.0, 1 - 2 * water_depth_m / diameter_m)))
    for i in range(1, n_defects):
        if g.random() < 0.15:
            kind = str(g.choice(["debris_invert", "ice_invert"]))
            x0 = float(g.uniform(1.0, length_m - 2.0))
            half = max(0.2, water_half * 0.8)
            c0 = 6.0 - half / TWO_PI * 12 * g.uniform(0.4, 1.0)
            c1 = 6.0 + half / TWO_PI * 12 * g.uniform(0.4, 1.0)
            ln = float(g.uniform(0.4, 1.2))
        else:
            x0 = float(g.uniform(0.5, length_m - 1.5))
            mat = "corrugated_metal" if x0 < j else older
            kind = str(g.choice(_WALL_KINDS_BY_MATERIAL[mat]))
            # Keep wall defects above the water line.
            lo_h = (water_half / TWO_PI * 12) + 6.0 + 0.3  # hours clockwise past the water
            c0 = float(g.uniform(lo_h, lo_h + 12 - 2 * (lo_h - 6.0) - 2.0)) % 12
            c1 = (c0 + float(g.uniform(0.6, 2.0))) % 12
            ln = float(g.uniform(0.2, 1.0))
        defects.append(
            {
                "id": f"D{i + 1:02d}",
                "kind": kind,
                "x_m": [round(x0, 3), round(min(length_m, x0 + ln), 3)],
                "clock": [round(c0, 2), round(c1, 2)],
                "severity": int(g.integers(1, 6)),
            }
        )
    data = {
        "name": name or f"random-{seed}",
        "description": f"random scene, seed {seed}",
        "culvert": {"length_m": length_m, "diameter_m": diameter_m},
        "sections": sections,
        "water": {"depth_m": water_depth_m},
        "defects": defects,
    }
    return validate(data, SceneConfig, f"generate_scene(seed={seed})")


def generate_scene(seed: int, **kwargs: Any) -> Scene:
    """A random scene (see :func:`generate_scene_config`)."""
    return scene_from_config(generate_scene_config(seed, **kwargs), f"generated:{seed}")


def scene_config_yaml(cfg: SceneConfig) -> str:
    """A scene config as YAML text that :func:`load_scene` reads back."""
    return yaml.safe_dump(cfg.model_dump(mode="json", exclude_defaults=False), sort_keys=False)
