"""Registering culverts: from the command line, from a simulator scene (its length, diameter
and material sections) or from an owner's list in YAML::

    culverts:
      - id: culvert-110
        name: Erie Canal Culvert 110 (Gasport)
        owner: NYS Canal Corporation
        asset_id: "110"
        scene: culvert-110            # length, diameter and sections from the scene file
        inlet: {lat_deg: 43.1966, lon_deg: -78.5783}   # optional
        outlet: {lat_deg: 43.1971, lon_deg: -78.5779}  # optional
        azimuth_deg: 20.5             # optional: bearing of +x, clockwise from north
      - id: c-2041
        name: Culvert 2041
        length_m: 38.0
        diameter_m: 1.5
        sections: [{x_m: [0, 38], material: concrete}]
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from sqlalchemy.orm import Session

from culvert_vision.archive import models as m
from culvert_vision.archive.errors import ArchiveError

CULVERT_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PortalSpec(_Strict):
    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)


class SectionSpec(_Strict):
    x_m: tuple[float, float]
    material: str = Field(min_length=1, max_length=64)
    note: str = ""

    @model_validator(mode="after")
    def _ordered(self) -> SectionSpec:
        if not self.x_m[0] < self.x_m[1]:
            raise ValueError(f"x_m must be [start, end] with start < end, got {list(self.x_m)}")
        return self


class CulvertSpec(_Strict):
    """One culvert to register (see the module docstring)."""

    id: str
    name: str = ""
    owner: str | None = None
    asset_id: str | None = None
    description: str = ""
    scene: str | None = None
    length_m: float | None = Field(default=None, gt=0.0)
    diameter_m: float | None = Field(default=None, gt=0.0)
    sections: list[SectionSpec] = Field(default_factory=list)
    inlet: PortalSpec | None = None
    outlet: PortalSpec | None = None
    azimuth_deg: float | None = Field(default=None, ge=0.0, lt=360.0)

    @model_validator(mode="after")
    def _check(self) -> CulvertSpec:
        if not CULVERT_ID.match(self.id):
            raise ValueError(
                f"culvert id {self.id!r} must be 1-64 letters, digits, '.', '_' or '-', "
                "starting with a letter or digit (e.g. culvert-110)"
            )
        if self.scene is None and (self.length_m is None or self.diameter_m is None):
            raise ValueError("give length_m and diameter_m, or a scene to take them from")
        if self.length_m is not None and self.sections:
            secs = sorted(self.sections, key=lambda s: s.x_m[0])
            if secs[0].x_m[0] < -1e-6 or secs[-1].x_m[1] > self.length_m + 1e-6:
                raise ValueError(f"sections must lie within 0-{self.length_m} m")
            for a, b in itertools.pairwise(secs):
                if b.x_m[0] < a.x_m[1] - 1e-6:
                    raise ValueError(f"sections overlap: {list(a.x_m)} and {list(b.x_m)}")
        return self


def _errors(err: ValidationError, source: str) -> str:
    out = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        out.append(f"{source}: {key}: {e['msg']}")
    return "\n".join(out)


def parse_spec(data: dict[str, Any], source: str = "culvert") -> CulvertSpec:
    try:
        return CulvertSpec.model_validate(data)
    except ValidationError as err:
        raise ArchiveError(_errors(err, source)) from None


class _SceneSection(BaseModel):
    model_config = ConfigDict(extra="ignore")
    x_m: tuple[float, float]
    material: str
    note: str = ""


class _SceneCulvert(BaseModel):
    model_config = ConfigDict(extra="ignore")
    length_m: float = Field(gt=0.0)
    diameter_m: float = Field(gt=0.0)


class _SceneFile(BaseModel):
    """What registering a culvert reads of a simulator scene file (the simulator itself
    validates the rest when it renders the scene)."""

    model_config = ConfigDict(extra="ignore")
    name: str
    description: str = ""
    culvert: _SceneCulvert
    sections: list[_SceneSection] = Field(min_length=1)


def scene_file(scene: str) -> Path:
    """A shipped scene's file (``culvert-110``) or the path given."""
    from culvert_vision.config.loader import packaged_config_path

    if scene.endswith((".yaml", ".yml")) or "/" in scene or Path(scene).exists():
        return Path(scene)
    p = packaged_config_path("scenes", f"{scene}.yaml")
    if not p.is_file():
        shipped = sorted(q.stem for q in p.parent.glob("*.yaml"))
        raise ArchiveError(
            f"no shipped scene named {scene!r} (shipped: {', '.join(shipped)}); give the path "
            "of a scene YAML file"
        )
    return p


def with_scene(spec: CulvertSpec) -> CulvertSpec:
    """Fill length, diameter and sections from the spec's scene where it leaves them out."""
    if spec.scene is None:
        return spec
    from culvert_vision.config.loader import ConfigError, load_model

    try:
        sc = load_model(scene_file(spec.scene), _SceneFile)
    except ConfigError as exc:
        raise ArchiveError(f"culvert {spec.id}: scene {spec.scene!r}: {exc}") from exc
    upd: dict[str, Any] = {"scene": sc.name}
    if spec.length_m is None:
        upd["length_m"] = sc.culvert.length_m
    if spec.diameter_m is None:
        upd["diameter_m"] = sc.culvert.diameter_m
    if not spec.sections:
        upd["sections"] = [
            SectionSpec(x_m=s.x_m, material=s.material, note=s.note) for s in sc.sections
        ]
    if not spec.name:
        upd["name"] = sc.description or sc.name
    return parse_spec({**spec.model_dump(), **{k: _dump(v) for k, v in upd.items()}})


def _dump(v: Any) -> Any:
    if isinstance(v, list):
        return [x.model_dump() if isinstance(x, BaseModel) else x for x in v]
    return v


def specs_from_yaml(path: str | Path) -> list[CulvertSpec]:
    """Culverts from a YAML: an owner's list (``culverts:``) or one simulator scene file."""
    from culvert_vision.config.loader import read_yaml

    p = Path(path)
    data = read_yaml(p)  # a missing, binary or malformed file: one line naming it
    if isinstance(data, dict) and isinstance(data.get("culverts"), list):
        return [
            with_scene(parse_spec(d if isinstance(d, dict) else {}, f"{p}: culverts[{i}]"))
            for i, d in enumerate(data["culverts"])
        ]
    if isinstance(data, dict) and "sections" in data and "culvert" in data:
        return [with_scene(parse_spec({"id": str(data.get("name", p.stem)), "scene": str(p)}))]
    raise ArchiveError(
        f"{p}: expected a list under 'culverts:' or a simulator scene file (name, culvert, "
        "sections); see `culvert-vision archive culvert add --help`"
    )


def _fields(spec: CulvertSpec) -> dict[str, Any]:
    assert spec.length_m is not None and spec.diameter_m is not None
    return {
        "name": spec.name or spec.id,
        "owner": spec.owner,
        "asset_id": spec.asset_id,
        "description": spec.description,
        "length_m": spec.length_m,
        "diameter_m": spec.diameter_m,
        "inlet_lat_deg": spec.inlet.lat_deg if spec.inlet else None,
        "inlet_lon_deg": spec.inlet.lon_deg if spec.inlet else None,
        "outlet_lat_deg": spec.outlet.lat_deg if spec.outlet else None,
        "outlet_lon_deg": spec.outlet.lon_deg if spec.outlet else None,
        "azimuth_deg": spec.azimuth_deg,
        "scene": spec.scene,
    }


def _sections(spec: CulvertSpec) -> list[tuple[float, float, str, str]]:
    return [(s.x_m[0], s.x_m[1], s.material, s.note) for s in spec.sections]


def add_culvert(session: Session, spec: CulvertSpec, *, update: bool = False) -> str:
    """Register a culvert; returns ``added``, ``unchanged`` or ``updated``. A different record
    under an existing id is refused unless ``update``."""
    spec = with_scene(spec)
    fields = _fields(spec)
    row = session.get(m.Culvert, spec.id)
    if row is None:
        row = m.Culvert(id=spec.id, **fields)
        row.sections = [
            m.CulvertSection(x_start_m=a, x_end_m=b, material=mat, note=n)
            for a, b, mat, n in _sections(spec)
        ]
        session.add(row)
        session.flush()
        return "added"
    same = all(getattr(row, k) == v for k, v in fields.items()) and [
        (s.x_start_m, s.x_end_m, s.material, s.note) for s in row.sections
    ] == sorted(_sections(spec))
    if same:
        return "unchanged"
    if not update:
        raise ArchiveError(
            f"culvert {spec.id!r} is registered with other details; pass --update to change "
            "them (its inspections stay as they are)"
        )
    for k, v in fields.items():
        setattr(row, k, v)
    row.sections = [
        m.CulvertSection(x_start_m=a, x_end_m=b, material=mat, note=n)
        for a, b, mat, n in _sections(spec)
    ]
    session.flush()
    return "updated"
