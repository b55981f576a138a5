"""One defect vocabulary (``core/defects.py``): the v2 answer schemas, the v2 prompts, the
condition coding and the simulator all read it, so they cannot disagree; and a kind added to
that one table (in a copy of the source tree, as a developer would add it) reaches all four."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import pytest
import yaml

from culvert_vision.condition import vocabulary
from culvert_vision.condition.config import ConditionConfig, load_condition_config
from culvert_vision.condition.measure import OUTLINE_OF_KIND
from culvert_vision.config.loader import ConfigError, packaged_config_path, validate
from culvert_vision.core.defects import (
    ANSWER_KINDS,
    INVERT_KINDS,
    KIND_NAMES,
    OM_KINDS,
    SIM_KINDS,
    VOCABULARY,
    WIDTH_KINDS,
    kind_enum_text,
)
from culvert_vision.core.kinds import KEYWORD_KINDS
from culvert_vision.sim import aging, scene
from culvert_vision.sim.looks import INVERT_LOOKS, WALL_LOOKS
from culvert_vision.vlm.prompts import load_prompt
from culvert_vision.vlm.schemas import AssessmentAnswerV2, ProposalAnswerV2, strict_json_schema

SRC = Path(__file__).resolve().parents[1] / "src"

#: The v2 prompts' hashes as recorded in runs before the enum was filled from the table: the
#: filled text must stay the hand-written text byte for byte (a changed prompt changes what a
#: VLM answers, and runs compare prompts by this hash).
RECORDED_SHA256 = {
    "assessment-v2": "4928e40ffc9abbd5b90033442d50284fb0d519a69bd466e6397850fc062a5103",
    "proposal-v2": "e43cbd020db107825dfd6cd2981e5b0de5751b8e8dedb7fc5a9e7385bf17be63",
}


def _kind_enum(model: Any) -> list[str]:
    schema = strict_json_schema(model)
    found: list[list[str]] = []

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if "kind" in node.get("properties", {}):
                found.append(node["properties"]["kind"]["enum"])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(schema)
    assert len(found) == 1, schema
    return found[0]


def test_names_are_unique_and_the_recorded_ones() -> None:
    assert len(set(KIND_NAMES)) == len(KIND_NAMES)
    assert "other" not in KIND_NAMES and (*KIND_NAMES, "other") == ANSWER_KINDS
    # the names runs, journals and scene files hold: these never change
    assert {"rust_staining", "cracking", "joint_offset", "debris_invert", "ice_invert"} <= set(
        KIND_NAMES
    )
    assert {"cracking", "joint_separation", "joint_offset"} == WIDTH_KINDS
    assert INVERT_KINDS == OM_KINDS == {"debris_invert", "ice_invert"}


def test_schemas_take_their_enum_from_the_table() -> None:
    assert _kind_enum(ProposalAnswerV2) == list(ANSWER_KINDS)
    assert _kind_enum(AssessmentAnswerV2) == list(ANSWER_KINDS)


@pytest.mark.parametrize("name", ["assessment-v2", "proposal-v2"])
def test_prompts_list_the_table_and_keep_their_recorded_text(name: str) -> None:
    prompt = load_prompt(name)
    _, user = prompt.render(rationale="r", box="b", n_closeups=1, context="", width=1, height=1)
    assert " ".join(kind_enum_text("").split()) in " ".join(user.split())
    assert "{{" not in user
    assert prompt.sha256 == RECORDED_SHA256[name]


def test_a_prompt_file_of_ones_own_gets_the_enum_filled(tmp_path: Path) -> None:
    text = (resources.files("culvert_vision.vlm.prompts") / "proposal-v2.yaml").read_text()
    (tmp_path / "mine.yaml").write_text(text.replace("name: proposal-v2", "name: mine"))
    prompt = load_prompt(tmp_path / "mine.yaml")
    assert '"ice_invert", "other"}' in prompt.spec.user and "{{" not in prompt.spec.user


def test_condition_coding_reads_the_table() -> None:
    assert vocabulary.KINDS == KIND_NAMES
    cfg = load_condition_config()
    assert set(cfg.kinds) == set(KIND_NAMES), "the shipped config codes every kind"
    assert {k for k, s in cfg.kinds.items() if s.state is None} == OM_KINDS
    # each keyword kind falls back to exactly one vocabulary kind; refinements name real kinds
    keywords = [k.keyword for k in VOCABULARY if k.keyword]
    assert len(keywords) == len(set(keywords)) and set(keywords) == set(KEYWORD_KINDS) - {"other"}
    assert {k for _, _, k in vocabulary._REFINE} <= set(KIND_NAMES)
    assert {k for k, _ in vocabulary._OTHER} <= set(KIND_NAMES)
    assert set(OUTLINE_OF_KIND) <= set(KIND_NAMES)


def test_a_condition_config_naming_a_kind_outside_the_table_is_refused() -> None:
    path = packaged_config_path("condition", "aashto-mbei-2019.yaml")
    data = yaml.safe_load(path.read_text())
    data["kinds"]["rust_stain"] = data["kinds"].pop("rust_staining")
    with pytest.raises(ConfigError, match=r"'rust_stain' are not in the defect vocabulary"):
        validate(data, ConditionConfig, str(path))


def test_the_simulator_reads_the_table_and_has_a_painter_for_every_look() -> None:
    assert scene.DEFECT_KINDS == SIM_KINDS
    assert set(scene.KIND_PHRASES) == set(SIM_KINDS)
    for k in VOCABULARY:
        if k.sim_look is None:
            continue
        looks = INVERT_LOOKS if k.invert else WALL_LOOKS
        assert k.sim_look in looks, f"{k.name}: add its look {k.sim_look!r} to sim/looks.py"
    assert set(WALL_LOOKS) | set(INVERT_LOOKS) == set(SIM_KINDS)  # every look is used
    # the simulator's own kind lists (aging, random scenes, joints, profiles) are sim kinds
    named = set(aging.AREA_KINDS) | set(scene.JOINT_KINDS) | set(scene.DEFAULT_PROFILES)
    named |= {k for ks in aging.NEW_KINDS.values() for k in ks}
    named |= {k for ks in scene._WALL_KINDS_BY_MATERIAL.values() for k in ks}
    assert named <= set(SIM_KINDS)


_ADDED = '    KindEntry("test_blister", "test blister", None, "rust_staining"),\n'

_PROBE = r"""
import json, sys
from dataclasses import replace
import numpy as np
import yaml
from culvert_vision.condition.coding import code_finding
from culvert_vision.condition.config import ConditionConfig, load_condition_config
from culvert_vision.condition.vocabulary import normalise_kind
from culvert_vision.config import load_rig
from culvert_vision.config.loader import packaged_config_path, validate
from culvert_vision.sim import LightState, SceneRenderer, load_scene, scene_truth
from culvert_vision.sim.scene import scene_from_dict
from culvert_vision.sim.aim import view_defect
from culvert_vision.sim.scene import DEFECT_KINDS, KIND_PHRASES
from culvert_vision.sim.robot import FLOOD_G
from culvert_vision.vlm.prompts import load_prompt
from culvert_vision.vlm.schemas import AssessmentAnswerV2, ProposalAnswerV2, strict_json_schema

out = {}
out["schema"] = json.dumps(strict_json_schema(ProposalAnswerV2)) + json.dumps(
    strict_json_schema(AssessmentAnswerV2))
out["answer"] = AssessmentAnswerV2.model_validate({"rationale": "r", "label": "Confirmed",
    "description": "d", "kind": "test_blister", "observations": []}).kind
out["prompts"] = {n: load_prompt(n).render(rationale="r", box="b", n_closeups=1, context="",
    width=1, height=1)[1] for n in ("proposal-v2", "assessment-v2")}
out["normalised"] = normalise_kind("Test blister")
args = dict(finding_id="F1", label="Confirmed", kind="test_blister", kind_source="v2",
            material="concrete", measurement=None)
out["uncoded"] = list(code_finding(load_condition_config(), **args).notes)
data = yaml.safe_load(packaged_config_path("condition", "aashto-mbei-2019.yaml").read_text())
data["kinds"]["test_blister"] = {"phrase": "test blister", "state": {"default": 2},
    "defects": {"any": {"defect": 1120, "name": "Efflorescence/Rust Staining", "pacp": "DAE",
    "grade": 2}}}
coded = code_finding(validate(data, ConditionConfig, "agency"), **args)
out["coded"] = [coded.pacp, coded.cs]
sc = load_scene("smoke").config.model_dump(mode="json")
sc["defects"] = [d for d in sc["defects"] if d["id"] != "D04"] + [
    {"id": "D04", "kind": "test_blister", "x_m": [7.5, 8.2], "clock": [10.5, 0.5], "severity": 3}]
s = scene_from_dict(sc)
out["sim_kinds"] = list(DEFECT_KINDS)
out["phrase"] = KIND_PHRASES["test_blister"]
out["truth"] = [d["kind"] for d in scene_truth(s)["defects"]]
rig = load_rig()
cam = rig.camera2.scaled(102, 85)
d = s.defects[-1]
pan, tilt, x = view_defect(rig, s, d)
T = rig.T_S_C2(pan, tilt, x)
res = SceneRenderer(s, seed=0).render(cam, T, lights=LightState(True, 1.0),
    flood_S=FLOOD_G + np.array([x, 0.0, 0.0]), inspection_S=T[:3, 3], inspection_dir_S=T[:3, 2])
inside = res.mask == len(s.defects)
out["mask_share"] = float(inside.mean())
# rust-coloured: redder than the wall around it
rgb = res.rgb.astype(float)
red = rgb[..., 0] - rgb[..., 2]
out["redder"] = float(red[inside].mean() - red[~inside & (res.mask == 0)].mean())
print(json.dumps(out))
"""


def test_a_kind_added_to_the_table_reaches_schemas_prompts_coding_and_simulator(
    tmp_path: Path,
) -> None:
    tree = tmp_path / "src"
    shutil.copytree(
        SRC / "culvert_vision",
        tree / "culvert_vision",
        ignore=shutil.ignore_patterns("__pycache__", "*.onnx", "interfaces"),
    )
    table = tree / "culvert_vision" / "core" / "defects.py"
    text = table.read_text()
    start = text.index("VOCABULARY: tuple[KindEntry, ...] = (")
    end = text.index("\n)\n", start) + 1  # the table's closing parenthesis
    table.write_text(text[:end] + _ADDED + text[end:])
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    # the schema enum and the answers
    assert out["schema"].count('"test_blister"') == 2 and out["answer"] == "test_blister"
    # both prompts, in the enum, before "other"
    for user in out["prompts"].values():
        assert '"ice_invert", "test_blister",' in " ".join(user.split())
        assert '"test_blister", "other"' in " ".join(user.split())
    # the condition coding: a kind of the vocabulary; coded once a config gives its codes
    assert out["normalised"] == "test_blister"
    assert out["uncoded"] == [
        "kind test_blister has no code in condition config aashto-mbei-2019: not coded"
    ]
    assert out["coded"] == ["DAE", 2]
    # the simulator: a scene may hold it, the oracle names it, the renderer paints it
    assert out["sim_kinds"][-1] == "test_blister" and out["phrase"] == "test blister"
    assert "test_blister" in out["truth"]
    assert out["mask_share"] > 0.02 and out["redder"] > 5.0
