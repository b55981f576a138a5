"""``export mcap``: a run folder read back with the ``mcap`` reader, channel by channel."""

from __future__ import annotations

import io
import json
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

pytest.importorskip("foxglove", reason="needs the [mcap] extra (foxglove-sdk)")
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image
from scipy.spatial.transform import Rotation

from culvert_vision.cli.main import build_app
from culvert_vision.export.mcap_run import (
    ExportError,
    check_transform,
    export_run,
    quaternion_xyzw,
)


def _mission(out: Path) -> Path:
    args = ["inspect", "--sim", "smoke", "--vlm", "sim-oracle", "--out", str(out), "--quiet"]
    res = CliRunner().invoke(build_app(), [*args, "--camera-scale", "0.25", "--no-report"])
    assert res.exit_code == 0, res.output[-600:]
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    return run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _mission(tmp_path_factory.mktemp("mission"))


def _journal(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run / "journal.jsonl").read_text().splitlines()]


def _decoded(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, str], Any]:
    """Every message of the file decoded through its own protobuf schema, by topic."""
    by_topic: dict[str, list[tuple[int, Any]]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((message.log_time, decoded))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return by_topic, schemas, metadata


def test_every_channel_reads_back_with_the_counts_the_journal_implies(
    run_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "m.mcap"
    summary = export_run(run_dir, out)
    msgs, schemas, metadata = _decoded(out)
    journal = _journal(run_dir)
    kinds = Counter(e["type"] for e in journal)
    findings = json.loads((run_dir / "findings.json").read_text())["findings"]
    assert {t: len(v) for t, v in msgs.items()} == summary.counts
    assert len(msgs["/mission/log"]) == len(journal)
    assert len(msgs["/camera1/image"]) == kinds["observation"] == len(msgs["/camera1/depth"])
    assert len(msgs["/camera2/image"]) == kinds["capture"] == len(msgs["/gimbal/joint_states"])
    assert len(msgs["/tf"]) == kinds["observation"] + kinds["capture"]
    assert schemas["/camera1/image"] == "foxglove.CompressedImage"
    assert schemas["/scene/findings"] == "foxglove.SceneUpdate"
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    ((_, update),) = msgs["/scene/findings"]
    placed = [f for f in findings if f.get("center_S") is not None]
    assert sorted(e.id for e in update.entities) == sorted(f"finding/{f['id']}" for f in placed)
    labels = {e.id: {kv.key: kv.value for kv in e.metadata}["label"] for e in update.entities}
    assert labels == {f"finding/{f['id']}": f["label"] for f in placed}
    # The mission plays back on its field clock: the span is the journal's simulated time.
    t_sim = [e["t_sim_s"] for e in journal]
    assert (summary.end_ns - summary.start_ns) / 1e9 == pytest.approx(max(t_sim) - min(t_sim))
    assert metadata["culvert-vision/mission"]["findings"] == str(len(findings))


def test_images_and_depth_decode_to_the_recorded_pixels(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "m.mcap"
    export_run(run_dir, out)
    msgs, _, _ = _decoded(out)
    frames = [e["event"]["frame"] for e in _journal(run_dir) if e["type"] == "observation"]
    for (_, img), (_, depth), fr in zip(
        msgs["/camera1/image"], msgs["/camera1/depth"], frames, strict=True
    ):
        rgb = np.asarray(Image.open(io.BytesIO(img.data)))
        assert img.format == "png" and img.frame_id == "camera1_optical"
        np.testing.assert_array_equal(rgb, np.asarray(Image.open(run_dir / fr["path"])))
        mm = np.frombuffer(depth.data, dtype="<u2").reshape(depth.height, depth.width)
        np.testing.assert_array_equal(mm, np.asarray(Image.open(run_dir / fr["depth_path"])))
        assert depth.encoding == "16UC1" and mm.max() > 0


def test_camera_transforms_are_the_journal_poses(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "m.mcap"
    export_run(run_dir, out)
    msgs, _, _ = _decoded(out)
    poses = {}
    for e in _journal(run_dir):
        if e["type"] == "observation":
            poses.setdefault("camera1_optical", []).append(e["event"]["frame"]["T_S_C1"])
        elif e["type"] == "capture":
            poses.setdefault("camera2_optical", []).append(e["event"]["capture"]["T_S_C2"])
    got: dict[str, list[np.ndarray]] = {}
    for _, tfs in msgs["/tf"]:
        for tf in tfs.transforms:
            assert tf.parent_frame_id == "culvert"
            if tf.child_frame_id == "gimbal":
                continue
            T = np.eye(4)
            q = tf.rotation
            T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
            T[:3, 3] = [tf.translation.x, tf.translation.y, tf.translation.z]
            got.setdefault(tf.child_frame_id, []).append(T)
    for child, expected in poses.items():
        np.testing.assert_allclose(np.stack(got[child]), np.asarray(expected), atol=1e-9)


def test_an_interrupted_run_without_findings_exports(run_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    (run / "findings.json").unlink()
    (run / "closeups" / sorted(p.name for p in (run / "closeups").glob("*.png"))[0]).unlink()
    summary = export_run(run)
    assert summary.path == run / "mission.mcap"
    assert "/scene/findings" not in summary.counts
    captures = sum(1 for e in _journal(run) if e["type"] == "capture")
    assert summary.counts["/camera2/image"] == captures - 1  # the missing file is skipped ...
    assert summary.counts["/camera2/calibration"] == captures  # ... and the pose still exported
    assert any("not in the run folder" in n for n in summary.notes)
    assert any("no findings.json" in n for n in summary.notes)


def test_cli_refuses_to_overwrite_and_names_the_flag(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "m.mcap"
    app = build_app()
    first = CliRunner().invoke(app, ["export", "mcap", str(run_dir), "--out", str(out), "--json"])
    assert first.exit_code == 0, first.output
    assert json.loads(first.output)["messages"]["/camera1/image"] >= 1
    again = CliRunner().invoke(app, ["export", "mcap", str(run_dir), "--out", str(out)])
    assert again.exit_code == 2 and "--force" in again.output
    forced = CliRunner().invoke(app, ["export", "mcap", str(run_dir), "--out", str(out), "--force"])
    assert forced.exit_code == 0
    with pytest.raises(ExportError, match=r"journal\.jsonl"):
        export_run(tmp_path, tmp_path / "x.mcap")


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_quaternion_round_trips_any_rotation(seed: int) -> None:
    R = Rotation.random(random_state=np.random.default_rng(seed)).as_matrix()
    x, y, z, w = quaternion_xyzw(R)
    assert w >= 0 and np.isclose(x * x + y * y + z * z + w * w, 1.0)
    np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), R, atol=1e-12)


def test_check_transform_names_the_shape() -> None:
    with pytest.raises(ValueError, match=r"\(3, 4\)"):
        check_transform(np.zeros((3, 4)), "T_S_C1")
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        check_transform(bad, "T_S_C1")
