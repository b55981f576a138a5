"""Ageing a scene: the same culvert some months later, as ground truth for a revisit.

:func:`age_scene` returns a new :class:`~culvert_vision.sim.scene.SceneConfig` in which every
defect keeps its ``id`` and changes at its own rate: cracks widen (``width_mm``) and lengthen
(their axial extent), stains, deposits and spalls grow in area (their extent, about their
centre), some are repaired (gone from the file) and new ones appear (new ids). The rates come
from the scene's ``progression:`` block where it names a defect, else they are drawn, seeded
per defect id. The aged scene keeps the name and the wall texture of the culvert it ages
(``texture_seed``), and may carry the robot's odometry offset and scale error of the second
run (``robot: {odometry_offset_m, odometry_scale_error}``). The truth of a change is the same
id in both files with other dimensions, an id gone, or a new id.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from culvert_vision.config.loader import validate
from culvert_vision.seeding import rng_for

#: Kinds whose area grows (their extent scales about its centre).
AREA_KINDS: frozenset[str] = frozenset(
    {
        "rust_staining",
        "corrosion_section_loss",
        "seepage_wet_staining",
        "efflorescence",
        "spalling",
    }
)
#: Kinds that may appear, by material (wall defects only, above the water).
NEW_KINDS: dict[str, tuple[str, ...]] = {
    "corrugated_metal": ("rust_staining", "seepage_wet_staining"),
    "concrete": ("cracking", "efflorescence", "seepage_wet_staining"),
    "stone_masonry": ("efflorescence", "seepage_wet_staining"),
}


class DefectRate(BaseModel):
    """How one defect changes per month (zero: stable)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    width_mm_per_month: float = Field(default=0.0, ge=-1.0, le=5.0)
    length_m_per_month: float = Field(default=0.0, ge=-0.5, le=1.0)
    #: Relative growth of the area per month (0.04: +4 % a month, not compounded).
    area_per_month: float = Field(default=0.0, ge=-0.08, le=1.0)


class ProgressionConfig(BaseModel):
    """A scene's ``progression:`` block: per-defect rates (defects it does not name are
    stable), which ones are repaired, how many new ones appear."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    rates: dict[str, DefectRate] = {}
    repaired: list[str] = []
    new: int = Field(default=0, ge=0, le=20)


def _drawn_rate(seed: int, defect: dict[str, Any]) -> DefectRate:
    g = rng_for(seed, "sim", "aging", defect["id"])
    kind = defect["kind"]
    if kind == "cracking":
        return DefectRate(
            width_mm_per_month=float(g.uniform(0.0, 0.06)),
            length_m_per_month=float(g.uniform(0.0, 0.02)),
        )
    if kind in AREA_KINDS:
        return DefectRate(area_per_month=float(g.uniform(0.0, 0.04)))
    return DefectRate()


def _grow(d: dict[str, Any], rate: DefectRate, months: float) -> dict[str, Any]:
    d = dict(d)
    x0, x1 = float(d["x_m"][0]), float(d["x_m"][1])
    if d["kind"] == "cracking":
        base = d.get("width_mm") or round(0.8 * int(d.get("severity", 3)), 3)
        d["width_mm"] = round(max(0.05, base + rate.width_mm_per_month * months), 3)
        dl = 0.5 * rate.length_m_per_month * months
        x0, x1 = x0 - dl, x1 + dl
    if rate.area_per_month:
        f = math.sqrt(max(0.05, 1.0 + rate.area_per_month * months))
        c, h = 0.5 * (x0 + x1), 0.5 * (x1 - x0) * f
        x0, x1 = c - h, c + h
        c0, c1 = float(d["clock"][0]), float(d["clock"][1])
        span = (c1 - c0) % 12.0
        mid = c0 + 0.5 * span
        half = min(5.5, 0.5 * span * f)
        d["clock"] = [round((mid - half) % 12.0, 3), round((mid + half) % 12.0, 3)]
    d["x_m"] = [round(x0, 3), round(x1, 3)]
    return d


def _free_spot(
    seed: int, i: int, cfg: dict[str, Any], taken: list[tuple[float, float]]
) -> tuple[float, float]:
    g = rng_for(seed, "sim", "aging", "new", i)
    length = float(cfg["culvert"]["length_m"])
    for _ in range(200):
        x0 = float(g.uniform(1.0, length - 2.0))
        x1 = x0 + float(g.uniform(0.4, 0.8))
        if all(x1 + 0.6 < a or x0 - 0.6 > b for a, b in taken):
            return round(x0, 3), round(x1, 3)
    raise ValueError("no free wall left for a new defect: age with fewer new ones")


def _material_at(cfg: dict[str, Any], x: float) -> str:
    for s in cfg["sections"]:
        if s["x_m"][0] <= x < s["x_m"][1]:
            return str(s["material"])
    return str(cfg["sections"][-1]["material"])


def _new_defects(
    seed: int, n: int, cfg: dict[str, Any], kept: list[dict[str, Any]], first_id: int
) -> list[dict[str, Any]]:
    taken = [(float(d["x_m"][0]), float(d["x_m"][1])) for d in kept]
    out = []
    for i in range(n):
        x0, x1 = _free_spot(seed, i, cfg, taken)
        taken.append((x0, x1))
        g = rng_for(seed, "sim", "aging", "new-kind", i)
        kinds = NEW_KINDS[_material_at(cfg, 0.5 * (x0 + x1))]
        c0 = float(g.uniform(1.0, 3.5)) if g.random() < 0.5 else float(g.uniform(8.5, 10.5))
        out.append(
            {
                "id": f"D{first_id + i:02d}",
                "kind": str(kinds[int(g.integers(len(kinds)))]),
                "x_m": [x0, x1],
                "clock": [round(c0, 2), round(c0 + float(g.uniform(0.8, 1.5)), 2)],
                "severity": int(g.integers(2, 4)),
                "note": "new since the earlier inspection",
            }
        )
    return out


def age_scene(
    cfg: Any,
    *,
    months: float,
    seed: int = 0,
    odometry_offset_m: float | None = None,
    odometry_scale_error: float | None = None,
    texture_seed: int = 0,
) -> Any:
    """The culvert of ``cfg`` (a SceneConfig) ``months`` later (a new SceneConfig).

    ``texture_seed`` is the seed the earlier inspection flew with (its wall texture)."""
    from culvert_vision.sim.scene import SceneConfig

    if not 0 < months <= 240:
        raise ValueError(f"months must be in (0, 240], got {months}")
    data = cfg.model_dump(mode="json", exclude_none=True)
    prog = ProgressionConfig.model_validate(data.pop("progression", None) or {})
    known = {d["id"] for d in data["defects"]}
    unknown = sorted((set(prog.rates) | set(prog.repaired)) - known)
    if unknown:
        raise ValueError(f"progression names defects the scene does not have: {unknown}")
    has_block = cfg.progression is not None
    repaired = set(prog.repaired)
    if not has_block:  # drawn: one wall defect repaired, one new
        wall = [d["id"] for d in data["defects"] if d["kind"] in AREA_KINDS]
        if wall:
            repaired = {wall[int(rng_for(seed, "sim", "aging", "repair").integers(len(wall)))]}
    kept = []
    for d in data["defects"]:
        if d["id"] in repaired:
            continue
        rate = prog.rates.get(d["id"]) if has_block else _drawn_rate(seed, d)
        kept.append(_grow(d, rate or DefectRate(), months) if rate else d)
    ids = [int(i[1:]) for i in known if i[1:].isdigit()]
    n_new = prog.new if has_block else 1
    kept += _new_defects(seed, n_new, data, kept, max(ids, default=0) + 1)
    L = float(data["culvert"]["length_m"])
    for d in kept:  # growth stays inside the culvert
        d["x_m"] = [max(0.0, d["x_m"][0]), min(L, d["x_m"][1])]
    data["defects"] = kept
    robot = dict(data.get("robot", {}))
    if odometry_offset_m is not None:
        robot["odometry_offset_m"] = odometry_offset_m
    if odometry_scale_error is not None:
        robot["odometry_scale_error"] = odometry_scale_error
    data["robot"] = robot
    data["texture_seed"] = cfg.texture_seed if cfg.texture_seed is not None else texture_seed
    data["aged_from"] = {
        "scene": cfg.name,
        "months": months,
        "seed": seed,
        "repaired": sorted(repaired),
        "new": [d["id"] for d in kept if d["id"] not in known],
    }
    data["description"] = f"{cfg.description or cfg.name}, {months:g} months later"
    return validate(data, SceneConfig, f"age({cfg.name}, {months} months)")
