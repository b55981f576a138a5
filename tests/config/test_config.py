"""Config files: the shipped rig loads, and mistakes are reported with file, key and fix."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from culvert_vision.config import ConfigError, default_rig_path, load_rig


def write_rig(tmp_path: Path, mutate: dict[str, object]) -> Path:
    data = yaml.safe_load(default_rig_path().read_text())
    for dotted, value in mutate.items():
        node = data
        *parents, leaf = dotted.split(".")
        for p in parents:
            node = node[p]
        if value is None:
            del node[leaf]
        else:
            node[leaf] = value
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_default_rig_is_the_design_rig() -> None:
    rig = load_rig()
    assert (rig.camera1.width, rig.camera1.height, rig.camera1.fx) == (1280, 720, 528.0)
    assert (rig.camera2.width, rig.camera2.height, rig.camera2.fx) == (2448, 2048, 2320.0)
    np.testing.assert_allclose(np.rad2deg(rig.pan_limits_rad), [-60, 60])
    np.testing.assert_allclose(np.rad2deg(rig.tilt_limits_rad), [-22.5, 22.5])
    assert rig.settle_s == 5.0 and rig.base_speed_m_s == 0.3


def test_typo_names_file_key_and_allowed_keys(tmp_path: Path) -> None:
    p = write_rig(tmp_path, {"camera2.fxx": 2000.0})
    with pytest.raises(ConfigError) as e:
        load_rig(p)
    msg = str(e.value)
    assert str(p) in msg and "camera2.fxx" in msg and "did you mean 'fx'" in msg
    assert "allowed keys" in msg and "cx" in msg


def test_bad_values_are_reported(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"camera1\.width.*greater than 0"):
        load_rig(write_rig(tmp_path, {"camera1.width": -5}))
    with pytest.raises(ConfigError, match="pan_limits_deg must be"):
        load_rig(write_rig(tmp_path, {"gimbal.pan_limits_deg": [60, -60]}))
    with pytest.raises(ConfigError, match=r"camera1\.fx: Field required"):
        load_rig(write_rig(tmp_path, {"camera1.fx": None}))


def test_missing_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_rig(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera1: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_rig(bad)
