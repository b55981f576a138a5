"""Scene files: the shipped scenes, validation errors that name the key, the generator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from culvert_vision.config import ConfigError
from culvert_vision.config.loader import packaged_config_path
from culvert_vision.sim import DEFECT_KINDS, generate_scene, list_scenes, load_scene, scene_truth
from culvert_vision.sim.scene import SceneConfig, scene_config_yaml


def write(tmp_path: Path, mutate) -> Path:
    data = yaml.safe_load(packaged_config_path("scenes", "smoke.yaml").read_text())
    mutate(data)
    p = tmp_path / "scene.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_shipped_scenes() -> None:
    assert {"culvert-110", "smoke"} <= set(list_scenes())
    sc = load_scene("culvert-110")
    assert sc.length_m == 66.0 and sc.radius_m == pytest.approx(0.6)
    assert {s.material for s in sc.sections} == {"corrugated_metal", "concrete", "stone_masonry"}
    assert len(sc.defects) >= 12
    assert sc.config.water.depth_m == pytest.approx(0.203)
    # The paper's ROI 1: the defect at the junction of the extension and the older section.
    j = sc.junctions_x_m[0]
    assert any(d.x_min_m <= j <= d.x_max_m and d.kind.startswith("joint") for d in sc.defects)
    # The robot stands on the invert: the gimbal is its height above the invert.
    assert sc.circle_S.center_z_m - sc.radius_m == pytest.approx(-0.65)
    for d in sc.defects:
        assert 0 <= d.angle_start_rad < 2 * np.pi <= d.angle_end_rad + 2 * np.pi
        assert d.angle_end_rad > d.angle_start_rad


def test_truth_is_jsonable_and_wraps_past_the_crown() -> None:
    import json

    sc = load_scene("smoke")
    t = json.loads(json.dumps(scene_truth(sc)))
    assert t["scene"] == "smoke" and t["culvert"]["length_m"] == 10.0
    d4 = next(d for d in t["defects"] if d["id"] == "D04")  # clock 10:30 -> 12:30
    assert d4["angle_end_rad"] > 2 * np.pi > d4["angle_start_rad"]
    assert d4["clock_start"] == pytest.approx(10.5) and d4["clock_end"] == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("mutate", "key"),
    [
        (lambda d: d["defects"][0].update(kindd="rust"), "defects.0.kindd: unknown key 'kindd'"),
        (lambda d: d["defects"][1].update(kind="mold"), "defects.1.kind"),
        (lambda d: d["culvert"].update(length_m=-3), "culvert.length_m"),
        (lambda d: d["sections"][0].update(material="wood"), "sections.0.material"),
        (
            lambda d: d["water"].update(depth=0.1),
            "water.depth: unknown key 'depth' (did you mean",
        ),
        (lambda d: d["defects"][0].update(clock=[3, 3]), "clock range"),
        (lambda d: d["sections"].pop(), "sections must cover"),
        (lambda d: d["defects"][1].update(id="D01"), "unique"),
    ],
)
def test_scene_errors_name_the_key(tmp_path: Path, mutate, key: str) -> None:
    p = write(tmp_path, mutate)
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    assert str(p) in str(e.value) and key in str(e.value)


def test_unknown_scene_name_lists_the_shipped_ones() -> None:
    with pytest.raises(ConfigError, match="culvert-110"):
        load_scene("no-such-scene")


def test_generator_is_seeded_valid_and_round_trips(tmp_path: Path) -> None:
    a, b, c = generate_scene(11), generate_scene(11), generate_scene(12)
    assert scene_truth(a) == scene_truth(b) and scene_truth(a) != scene_truth(c)
    assert len(a.defects) == 8 and all(d.kind in DEFECT_KINDS for d in a.defects)
    p = tmp_path / "gen.yaml"
    p.write_text(scene_config_yaml(a.config))
    again = load_scene(p)
    assert isinstance(again.config, SceneConfig)
    assert scene_truth(again)["defects"] == scene_truth(a)["defects"]


def test_generated_wall_defects_stay_above_the_water() -> None:
    for seed in range(6):
        sc = generate_scene(seed)
        r, depth = sc.radius_m, sc.config.water.depth_m
        half = np.arccos(1 - depth / r)  # half-angle of the wetted arc around the invert
        for d in sc.defects:
            if d.kind in ("debris_invert", "ice_invert"):
                continue
            angs = np.linspace(d.angle_start_rad, d.angle_end_rad, 50) % (2 * np.pi)
            assert np.all(np.abs(angs - np.pi) > half), (seed, d.id)
