"""`culvert-vision sim render` and `culvert-vision sim scenes` (small cameras via --rig)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml
from PIL import Image
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.config import default_rig_path

runner = CliRunner()


def small_rig_file(tmp_path: Path) -> Path:
    d = yaml.safe_load(default_rig_path().read_text())
    for cam, (w, h) in (("camera1", (320, 180)), ("camera2", (306, 256))):
        c = d[cam]
        s = w / c["width"]
        c.update(width=w, height=h, fx=c["fx"] * s, fy=c["fy"] * s, cx=c["cx"] * s, cy=c["cy"] * s)
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def test_scenes_lists_the_shipped_scenes() -> None:
    res = runner.invoke(build_app(), ["sim", "scenes", "--json"])
    assert res.exit_code == 0, res.output
    names = {r["name"] for r in json.loads(res.output)}
    assert {"culvert-110", "smoke"} <= names


def test_render_camera1_writes_images_depth_mask_truth(tmp_path: Path) -> None:
    out = tmp_path / "c1"
    rig = small_rig_file(tmp_path)
    res = runner.invoke(
        build_app(),
        ["sim", "render", "--scene", "smoke", "--x", "1.5", "--rig", str(rig), "--out", str(out)],
    )
    assert res.exit_code == 0, res.output
    rgb = np.asarray(Image.open(out / "rgb.png"))
    assert rgb.shape == (180, 320, 3)
    depth = np.load(out / "depth.npy")
    mm = np.asarray(Image.open(out / "depth_mm.png"))
    assert depth.dtype == np.float32 and mm.dtype == np.uint16
    ok = np.isfinite(depth)
    assert np.allclose(mm[ok], np.round(depth[ok] * 1000), atol=1) and np.all(mm[~ok] == 0)
    mask = np.load(out / "mask.npy")
    truth = json.loads((out / "truth.json").read_text())
    assert truth["scene"] == "smoke" and truth["frame"]["camera"] == 1
    counts = truth["frame"]["pixel_counts"]
    for i, did in truth["frame"]["mask_ids"].items():
        assert counts.get(did, 0) == int(np.sum(mask == int(i)))


def test_render_camera2_aimed_at_a_defect(tmp_path: Path) -> None:
    out = tmp_path / "c2"
    rig = small_rig_file(tmp_path)
    res = runner.invoke(
        build_app(),
        ["sim", "render", "--scene", "smoke", "--aim", "D03", "--rig", str(rig), "--out", str(out)],
    )
    assert res.exit_code == 0, res.output
    mask = np.load(out / "mask.npy")
    assert mask.shape == (256, 306) and mask[128, 153] == 3
    assert json.loads((out / "truth.json").read_text())["frame"]["camera"] == 2


def test_render_bad_scene_and_camera_are_clean_errors(tmp_path: Path) -> None:
    res = runner.invoke(build_app(), ["sim", "render", "--scene", "nope", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "shipped scenes" in res.output
    res = runner.invoke(build_app(), ["sim", "render", "--camera", "3", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--camera" in res.output
