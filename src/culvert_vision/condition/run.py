"""The rim: condition coding of a whole run folder. Reads findings, close-ups, the rig, the
culvert fits of the journal and the culvert's description (sections, site), measures each
confirmed finding on its best close-up, codes it and summarises the culvert.

Works on run folders of any age: findings without v2 fields take their kind from the keyword
map of ``core/kinds.py``; a run without fits in its journal measures on the culvert of its
description (noted)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from culvert_vision.condition.coding import CodedFinding, CulvertSummary, code_finding, summarise
from culvert_vision.condition.config import (
    DEFAULT_CONDITION_CONFIG,
    ConditionConfig,
    MeasurementSpec,
    load_condition_config,
)
from culvert_vision.condition.crackmodel import CrackSegmenter
from culvert_vision.condition.measure import OUTLINE_OF_KIND, Measurement, View, measure_window
from culvert_vision.condition.mosaic import Mosaic, Tile, build_mosaic
from culvert_vision.condition.vocabulary import (
    clean_observations,
    kind_from_text,
    normalise_kind,
    observations_from_text,
)
from culvert_vision.condition.wallmap import project_patch_window
from culvert_vision.config.inputs import load_rgb
from culvert_vision.errors import InputError
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.rig import Rig

#: Cracks are measured on at most this many pixels a side around the patch's centre.
MAX_CRACK_WINDOW_PX = 1600


@dataclass(frozen=True)
class CulvertDescription:
    """What the owner knows of the culvert: its length, diameter, the barrel's sections
    (x0, x1, material) and where the portal is (``site``: portal_lat_deg, portal_lon_deg,
    azimuth_deg)."""

    length_m: float
    diameter_m: float
    sections: tuple[tuple[float, float, str], ...]
    site: dict[str, Any] | None = None
    source: str = ""

    def material_at(self, x_m: float | None) -> str | None:
        if x_m is None or not self.sections:
            return None
        for x0, x1, mat in self.sections:
            if x0 <= x_m < x1:
                return mat
        return self.sections[-1][2] if x_m >= self.sections[-1][1] else self.sections[0][2]


class _Section(BaseModel):
    model_config = ConfigDict(extra="ignore")
    x_m: tuple[float, float]
    material: str


class _Culvert(BaseModel):
    model_config = ConfigDict(extra="ignore")
    length_m: float = Field(gt=0)
    diameter_m: float = Field(gt=0)


class _Site(BaseModel):
    model_config = ConfigDict(extra="forbid")
    portal_lat_deg: float = Field(ge=-90, le=90)
    portal_lon_deg: float = Field(ge=-180, le=180)
    azimuth_deg: float = Field(ge=0, lt=360)
    structure_id: str = ""
    note: str = ""


class CulvertFile(BaseModel):
    """A culvert description file: the keys of a scene file that describe the structure
    (``culvert``, ``sections``, ``site``); others (defects, lighting) are ignored, so a scene
    file is also a culvert description."""

    model_config = ConfigDict(extra="ignore")
    name: str = ""
    culvert: _Culvert
    sections: list[_Section] = Field(min_length=1)
    site: _Site | None = None


def describe_culvert(path_or_scene: str | Path) -> CulvertDescription:
    """A culvert description from a YAML file (see :class:`CulvertFile`) or the name of a
    shipped scene; raises ``ConfigError`` naming the file and the bad key."""
    from culvert_vision.config.loader import load_model, packaged_config_path

    p = Path(path_or_scene)
    if not p.is_file() and not str(path_or_scene).endswith((".yaml", ".yml")):
        p = packaged_config_path("scenes", f"{path_or_scene}.yaml")
    cf = load_model(p, CulvertFile)
    secs = tuple(
        (s.x_m[0], s.x_m[1], s.material) for s in sorted(cf.sections, key=lambda s: s.x_m[0])
    )
    return CulvertDescription(
        cf.culvert.length_m,
        cf.culvert.diameter_m,
        secs,
        None if cf.site is None else cf.site.model_dump(),
        str(p),
    )


def _description_of_run(run: Any) -> tuple[CulvertDescription | None, str | None]:
    truth = run.truth or {}
    if truth.get("sections"):
        c = truth.get("culvert", {})
        secs = tuple(
            (float(s["x_m"][0]), float(s["x_m"][1]), str(s["material"])) for s in truth["sections"]
        )
        return (
            CulvertDescription(
                float(c.get("length_m", secs[-1][1])),
                2 * float(c.get("radius_m", 0.6)),
                secs,
                truth.get("site"),
                "truth.json",
            ),
            None,
        )
    if run.scene:
        try:
            return describe_culvert(run.scene), None
        except (ValueError, OSError) as exc:
            return None, f"culvert description of scene {run.scene!r} not found ({exc})"
    return None, "no culvert description (sections, site): pass --culvert FILE"


def _fits(journal: list[dict[str, Any]]) -> dict[int, CulvertCircle]:
    out: dict[int, CulvertCircle] = {}
    for e in journal:
        ev = e.get("event")
        fit = ev.get("fit") if isinstance(ev, dict) else None
        if not isinstance(fit, dict):
            continue
        try:
            out[int(fit["waypoint"])] = CulvertCircle(
                float(fit["radius_m"]), float(fit["center_y_m"]), float(fit["center_z_m"])
            )
        except (KeyError, TypeError, ValueError):
            continue
    return out


def _camera_of(c: Any, rig: Rig, size: tuple[int, int]) -> PinholeCamera:
    spec = (c.model_extra or {}).get("camera")
    if isinstance(spec, dict):
        return PinholeCamera.from_mapping(spec)
    cam = rig.camera2
    if (cam.width, cam.height) != size:
        cam = cam.scaled(*size)
    return cam


def v2_details(raw: str | None) -> dict[str, Any] | None:
    """The v2 fields (``kind``, ``observations``) of an assessment's raw answer text, checked
    against the vocabulary (the schema is ``vlm.schemas.AssessmentAnswerV2``): unknown values
    are dropped and listed under ``rejected``. None when the answer has no v2 fields (a v1
    answer, free text) or is no JSON object."""
    import json

    if not raw:
        return None
    a, b = raw.find("{"), raw.rfind("}")
    if a < 0 or b <= a:
        return None
    try:
        value = json.loads(raw[a : b + 1])
    except json.JSONDecodeError:
        return None
    if not isinstance(value, dict) or ("kind" not in value and "observations" not in value):
        return None
    kind = normalise_kind(str(value.get("kind") or ""))
    obs_in = value.get("observations") or []
    obs_in = obs_in if isinstance(obs_in, list) else [obs_in]
    obs = clean_observations(obs_in)
    rejected = [f"observation {o!r}" for o in obs_in if clean_observations([o]) == []]
    if kind is None and str(value.get("kind") or "other") != "other":
        rejected.append(f"kind {value.get('kind')!r}")
    return {"kind": kind, "observations": obs, "rejected": rejected}


def assessment_answers(journal: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The last successful assessment record per ROI id, from the journal."""
    out: dict[str, dict[str, Any]] = {}
    for e in journal:
        if e.get("type") != "assessment":
            continue
        ev = e.get("event")
        rec = ev.get("assessment") if isinstance(ev, dict) else None
        if isinstance(rec, dict) and isinstance(rec.get("roi_id"), str) and rec.get("label"):
            out[rec["roi_id"]] = rec
    return out


def finding_kind(f: Any, answer: dict[str, Any] | None = None) -> tuple[str | None, str, list[str]]:
    """(vocabulary kind, where it came from, observations) of a finding: the v2 fields of its
    assessment answer (``condition_observations`` in findings.json, else the journal's raw
    answer) where present, else the keyword map over its texts."""
    extra = f.model_extra or {}
    v2 = extra.get("condition_observations")
    if not isinstance(v2, dict) and answer is not None:
        v2 = v2_details(answer.get("raw"))
    texts = [f.description if f.label != "Not Confirmed" else None, f.rationale]
    if isinstance(v2, dict):
        k = normalise_kind(v2.get("kind"))
        obs = clean_observations(v2.get("observations") or [])
        if k is not None:
            return k, "v2", obs
    return kind_from_text(f.kind, texts), "text", observations_from_text(texts)


@dataclass
class ConditionReport:
    """The condition coding of a run: coded findings, the culvert summary, and notes."""

    config: ConditionConfig
    coded: list[CodedFinding]
    summary: CulvertSummary
    culvert: CulvertDescription | None
    notes: list[str] = field(default_factory=list)

    def by_finding(self) -> dict[str, CodedFinding]:
        return {c.finding_id: c for c in self.coded}

    def to_json(self) -> dict[str, Any]:
        return {
            "schema": "culvert-vision/condition/1",
            "config": self.config.name,
            "sources": self.config.sources,
            "verify_note": self.config.verify_note,
            "suggestion_note": "ratings and states are suggestions for the inspector",
            "culvert": None
            if self.culvert is None
            else {
                "length_m": self.culvert.length_m,
                "diameter_m": self.culvert.diameter_m,
                "sections": [list(s) for s in self.culvert.sections],
                "site": self.culvert.site,
                "source": self.culvert.source,
            },
            "findings": [c.to_json() for c in self.coded],
            "summary": self.summary.to_json(),
            "notes": self.notes,
        }


def _measure(
    run: Any, f: Any, kind: str | None, rig: Rig, fits: dict[int, CulvertCircle],
    fallback: CulvertCircle | None, spec: MeasurementSpec, notes: list[str],
    seed_xa: tuple[float, float] | None = None,
    segmenter: CrackSegmenter | None = None,
) -> Measurement | None:  # fmt: skip
    """The finding measured on the close-up that frames most of its patch (None: no kind
    that a close-up measures, no pose, no image, no culvert). A close-up that cannot be read
    costs this finding its measurement only: noted (``f.id: ...``) and skipped. ``seed_xa``
    (x m, wall angle rad): a region's outline is the component there (a revisit's known
    defect, where the earlier close-up outlined it), not the one nearest the window's centre."""

    if kind is None or kind not in OUTLINE_OF_KIND or f.extent is None:
        return None
    circle = fits.get(f.waypoint) if f.waypoint is not None else None
    circle = circle or (next(iter(fits.values())) if fits else fallback)
    if circle is None:
        notes.append(f"{f.id}: no culvert fit to measure on")
        return None
    if is_tiled(f):
        return _measure_mosaic(run, f, kind, rig, circle, spec)
    best = measurement_view(run, f, rig, circle, notes)
    if best is None:
        return None
    c, view, win = best
    e = f.extent
    if OUTLINE_OF_KIND[kind] in ("crack", "joint"):  # both measured at full resolution
        win = _cap(win, MAX_CRACK_WINDOW_PX)
    p = run.resolve(c.path)
    assert p is not None
    try:
        rgb = load_rgb(p, "close-up")
    except InputError as exc:
        notes.append(f"{f.id}: {exc}; not measured")
        return None
    u0, v0, u1, v1 = win
    seed = None if seed_xa is None else _seed_in(view, win, seed_xa)
    m = measure_window(
        rgb[v0:v1, u0:u1], view, win, kind, spec,
        x_range_m=(e.x_min_m, e.x_max_m), seed_rc=seed, segmenter=segmenter,
    )  # fmt: skip
    return _tag(m, c.path, win)


def measurement_view(
    run: Any, f: Any, rig: Rig, circle: CulvertCircle, notes: list[str] | None = None
) -> tuple[Any, View, tuple[int, int, int, int]] | None:
    """The close-up of ``f`` that frames most of its patch, its calibrated view and the
    patch's window in it (u0, v0, u1, v1), or None (no readable close-up frames it)."""
    e = f.extent
    best: tuple[int, Any, Any, tuple[int, int, int, int]] | None = None
    for c in f.closeups:
        if c.pan_deg is None or c.tilt_deg is None or c.x_m is None:
            continue
        p = run.resolve(c.path)
        if p is None or not p.is_file():
            continue
        size = _image_size(p)
        if isinstance(size, str):
            if notes is not None:
                notes.append(f"{f.id}: close-up {c.path} cannot be read ({size}); not measured")
            continue
        cam = _camera_of(c, rig, size)
        T = rig.T_S_C2(math.radians(c.pan_deg), math.radians(c.tilt_deg), c.x_m)
        win = project_patch_window(
            cam, T, circle, (e.x_min_m, e.x_max_m), (e.angle_start_rad, e.angle_end_rad), 0.3
        )
        if win is None:
            continue
        area = (win[2] - win[0]) * (win[3] - win[1])
        if best is None or area > best[0]:
            best = (area, c, View(cam, T, circle), win)
    return None if best is None else best[1:]


def _image_size(p: Path) -> tuple[int, int] | str:
    """An image's (width, height), or why it cannot be read."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(p) as im:
            w, h = im.size
            return (int(w), int(h))
    except UnidentifiedImageError:
        return "not an image file"
    except (OSError, ValueError, SyntaxError) as exc:
        return f"{type(exc).__name__}: {str(exc).replace(str(p), p.name)}"


def _seed_in(
    view: View, win: tuple[int, int, int, int], seed_xa: tuple[float, float]
) -> tuple[int, int] | None:
    """(row, col) in the window of the wall point (x, angle), or None outside it."""
    from culvert_vision.geometry.culvert import wall_point
    from culvert_vision.geometry.transforms import apply_transform, invert_transform

    p_S = wall_point(seed_xa[0], seed_xa[1], view.circle).reshape(1, 3)
    uv, z = view.camera.project(apply_transform(invert_transform(view.T_S_C), p_S))
    u, v = float(uv[0, 0]), float(uv[0, 1])
    if not (z[0] > 0 and win[0] <= u < win[2] and win[1] <= v < win[3]):
        return None
    return int(v - win[1]), int(u - win[0])


#: Mosaic pixel (m) each outline is measured at: cracks and joints near the close-ups' own
#: resolution, regions at the 1.5 mm their outlines are measured at anyway.
MOSAIC_CELL_M: dict[str, float] = {"crack": 0.0005, "joint": 0.001}
#: On a mosaic, crack components fainter than this share of the darkest are the wall's texture.
MOSAIC_CRACK_STRONG_SHARE = 0.4
#: Outlines read from brightness: their mosaics divide the inspection light's falloff out.
FLATTENED: frozenset[str] = frozenset({"wet", "dark", "bright"})
#: The mosaic reaches this far (m) past the finding's patch on every side.
MOSAIC_MARGIN_M = 0.12


def is_tiled(f: Any) -> bool:
    """Whether a finding was imaged in tiles (its viewpoint lists them, several close-ups)."""
    vp = f.viewpoint
    return vp is not None and bool(getattr(vp, "tiles", None)) and len(f.closeups) > 1


def finding_mosaic(
    run: Any, f: Any, rig: Rig, circle: CulvertCircle, cell_m: float = 0.0015, flatten: bool = False
) -> Mosaic | None:
    """The mosaic of a tiled finding's close-ups over its patch (grown by
    ``MOSAIC_MARGIN_M``), registered on the culvert ``circle``; None without close-ups."""
    e = f.extent
    if e is None:
        return None
    tiles = []
    for c in f.closeups:
        if c.pan_deg is None or c.tilt_deg is None or c.x_m is None:
            continue
        p = run.resolve(c.path)
        if p is None or not p.is_file():
            continue
        try:
            rgb = load_rgb(p, "close-up")
        except InputError:  # an unreadable tile leaves a gap in the mosaic, not a failure
            continue
        cam = _camera_of(c, rig, (rgb.shape[1], rgb.shape[0]))
        T = rig.T_S_C2(math.radians(c.pan_deg), math.radians(c.tilt_deg), c.x_m)
        tiles.append(Tile(rgb, cam, T, c.path))
    if not tiles:
        return None
    g = MOSAIC_MARGIN_M
    da = g / circle.radius_m
    return build_mosaic(
        tiles,
        circle,
        (e.x_min_m - g, e.x_max_m + g),
        (e.angle_start_rad - da, e.angle_end_rad + da),
        cell_m,
        flatten=flatten,
    )


def _measure_mosaic(
    run: Any, f: Any, kind: str, rig: Rig, circle: CulvertCircle, spec: MeasurementSpec
) -> Measurement | None:
    """A tiled finding measured on the mosaic of its close-ups (a crack's length across the
    tiles, a stain's area over them)."""
    from dataclasses import replace

    outline = OUTLINE_OF_KIND[kind]
    flat = outline in FLATTENED
    mos = finding_mosaic(run, f, rig, circle, MOSAIC_CELL_M.get(outline, 0.0015), flat)
    if mos is None:
        return None
    H, W = mos.view.shape
    e = f.extent
    m = measure_window(
        mos.rgb,
        mos.view,
        (0, 0, W, H),
        kind,
        spec,
        x_range_m=(e.x_min_m, e.x_max_m),
        crack_strong_share=MOSAIC_CRACK_STRONG_SHARE,
    )
    note = (
        f"measured on the mosaic of {len(f.closeups)} tiled close-ups "
        f"({mos.covered_share:.0%} of the mosaic seen, {mos.view.cell_m * 1000:.2g} mm a pixel)"
    )
    return replace(m, closeup=None, window=None, notes=(note, *m.notes))


def _tag(m: Measurement, path: str, win: tuple[int, int, int, int]) -> Measurement:
    from dataclasses import replace

    return replace(m, closeup=path, window=win)


def _cap(win: tuple[int, int, int, int], n: int) -> tuple[int, int, int, int]:
    u0, v0, u1, v1 = win
    cu, cv = (u0 + u1) // 2, (v0 + v1) // 2
    h = n // 2
    return (max(u0, cu - h), max(v0, cv - h), min(u1, cu + h), min(v1, cv + h))


def assess_run(
    run_dir: str | Path,
    *,
    config: str | Path | ConditionConfig = DEFAULT_CONDITION_CONFIG,
    culvert: str | Path | CulvertDescription | None = None,
    measure: bool = True,
    crack_model: str | Path | None = None,
) -> ConditionReport:
    """Code every finding of a run folder and summarise the culvert (see the module doc).
    Cracks are found by ``crack_model`` (an ONNX file, or "ridge"), by default the shipped
    model where installed, else the ridge filter; each measurement names its segmenter."""
    from culvert_vision.condition.crackmodel import crack_segmenter
    from culvert_vision.runfolder import read_run

    cfg = config if isinstance(config, ConditionConfig) else load_condition_config(config)
    run = read_run(run_dir)
    rig, rig_note = run.rig, run.rig_note
    notes = [rig_note] if rig_note else []
    if isinstance(culvert, CulvertDescription):
        desc: CulvertDescription | None = culvert
    elif culvert is not None:
        desc = describe_culvert(culvert)
    else:
        desc, why = _description_of_run(run)
        if why:
            notes.append(why)
    fits = _fits(run.journal)
    fallback = None
    if not fits and run.truth and "culvert" in run.truth:
        c = run.truth["culvert"]
        fallback = CulvertCircle(
            float(c["radius_m"]), float(c.get("center_y_m", 0.0)), float(c.get("center_z_m", 0.0))
        )
        notes.append("no culvert fit in the journal: close-ups measured on the scene's culvert")
    coded: list[CodedFinding] = []
    segmenter = crack_segmenter(crack_model, cfg.measurement.crack_contrast) if measure else None
    answers = assessment_answers(run.journal)
    for f in sorted(run.findings.findings, key=lambda f: f.sort_key):
        kind, source, obs = finding_kind(f, answers.get(f.id))
        positive = f.label in ("Confirmed", "Partially Confirmed")
        mine: list[str] = []
        m = (
            _measure(run, f, kind, rig, fits, fallback, cfg.measurement, mine, segmenter=segmenter)
            if (measure and positive)
            else None
        )
        notes.extend(mine)
        e = f.extent
        coded.append(
            _with_notes(
                code_finding(
                    cfg,
                    finding_id=f.id,
                    label=f.label,
                    kind=kind,
                    kind_source=source if kind else "none",
                    material=desc.material_at(f.x_m) if desc else None,
                    measurement=m,
                    observations=obs,
                    x_m=f.x_m,
                    x_range_m=None if e is None else (e.x_min_m, e.x_max_m),
                    clock_range=None
                    if e is None
                    else (_clock(e.angle_start_rad), _clock(e.angle_end_rad)),
                ),
                mine,
            )
        )
    covered = run.findings.summary.length_covered_m
    inspected = (0.0, float(covered)) if covered else None
    sections = desc.sections if desc else ()
    return ConditionReport(cfg, coded, summarise(cfg, coded, sections, inspected), desc, notes)


def _with_notes(c: CodedFinding, notes: list[str]) -> CodedFinding:
    """The coded finding with its own measurement notes (shown next to it in the report)."""
    from dataclasses import replace

    return replace(c, notes=(*c.notes, *notes)) if notes else c


def _clock(angle_rad: float) -> float:
    h = (angle_rad % (2 * math.pi)) / (2 * math.pi) * 12.0
    return 12.0 if h <= 1e-9 else h
