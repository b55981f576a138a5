"""evaluate-images on a tiny folder of labelled photos, and the train command's errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.condition.crackgen import generate_sample


def _folder(tmp_path: Path, n: int = 3) -> tuple[Path, Path]:
    images, masks = tmp_path / "images", tmp_path / "masks"
    images.mkdir()
    masks.mkdir()
    rng = np.random.default_rng(7)
    for i in range(n):
        g, m = generate_sample(rng, 160, p_crack=1.0)
        Image.fromarray(np.repeat(g[..., None], 3, axis=2)).save(images / f"wall{i}.jpg")
        Image.fromarray((m * 255).astype(np.uint8)).save(masks / f"wall{i}.png")
    return images, masks


def test_evaluate_images_prints_the_figures_and_saves_predictions(tmp_path: Path) -> None:
    images, masks = _folder(tmp_path)
    out = tmp_path / "pred"
    res = CliRunner().invoke(
        build_app(),
        ["evaluate-images", str(images), "--masks", str(masks), "--crack-model", "ridge",
         "--save-predictions", str(out), "--json"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    r = json.loads(res.output)
    assert r["segmenter"] == "ridge filter" and r["images"] == 3
    assert 0.0 <= r["f"] <= 1.0 and r["cracks"] >= 3
    assert r["false_cracks"]["crops"] >= 0
    saved = sorted(p.name for p in out.iterdir())
    assert saved == ["wall0.png", "wall1.png", "wall2.png"]
    with Image.open(out / "wall0.png") as im:
        assert im.size == (160, 160)


def test_evaluate_images_names_a_missing_model_and_a_missing_mask_folder(tmp_path: Path) -> None:
    images, masks = _folder(tmp_path, 1)
    app = build_app()
    res = CliRunner().invoke(
        app, ["evaluate-images", str(images), "--masks", str(masks), "--crack-model", "x.onnx"]
    )
    assert res.exit_code == 2 and "x.onnx" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(app, ["evaluate-images", str(images), "--masks", "nowhere"])
    assert res.exit_code == 2 and "nowhere" in res.output


def test_train_crack_model_without_the_train_extra_names_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    images, masks = _folder(tmp_path, 1)
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch now fails
    res = CliRunner().invoke(
        build_app(),
        ["train", "crack-model", "--images", str(images), "--masks", str(masks),
         "--out", str(tmp_path / "m.onnx")],
    )  # fmt: skip
    assert res.exit_code == 2
    assert "culvert-vision[train]" in res.output


@pytest.mark.parametrize("command", [["inspect", "--sim", "smoke"], ["report", "runs/none"]])
def test_a_missing_crack_model_stops_report_and_inspect_naming_it(
    command: list[str], tmp_path: Path
) -> None:
    missing = tmp_path / "gone.onnx"
    res = CliRunner().invoke(build_app(), [*command, "--crack-model", str(missing)])
    assert res.exit_code == 2, res.output
    out = "".join(res.output.split())  # the console wraps long paths
    assert "gone.onnx" in out and "Traceback" not in res.output
