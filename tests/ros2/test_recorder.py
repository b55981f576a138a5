"""``McapRecorder``: topics off a real graph into MCAP, read back with mcap-ros2-support."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from culvert_vision.ros2.recorder import McapRecorder


def _wait(pred: Any, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.02)


def test_recorded_images_and_odometry_decode_to_what_was_published(
    graph: Any, tmp_path: Path
) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    out = tmp_path / "rec.mcap"
    # The image's type given, the odometry's taken from its publisher; nobody publishes /gone.
    topics = {"/zed/zed_node/rgb/color/rect/image": "sensor_msgs/msg/Image", "/odometry": None}
    pub_node = graph.create_node("publisher")
    pub_img = pub_node.create_publisher(
        Image, "/zed/zed_node/rgb/color/rect/image", qos_profile_sensor_data
    )
    pub_odom = pub_node.create_publisher(Odometry, "/odometry", qos_profile_sensor_data)
    rec = McapRecorder(out, {**topics, "/gone": None})
    rec.setup(graph.create_node("recorder"))
    assert rec.topics["/odometry"] == "nav_msgs/msg/Odometry" and rec.skipped == ["/gone"]
    _wait(lambda: pub_img.get_subscription_count() > 0 and pub_odom.get_subscription_count() > 0)
    rng = np.random.default_rng(4)
    sent = []
    for i in range(5):
        px = rng.integers(0, 255, size=(6, 8, 4), dtype=np.uint8)
        img = Image(height=6, width=8, encoding="bgra8", step=32, data=px.tobytes())
        img.header.frame_id = "zed_left_camera_frame_optical"
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = "odom", "body"
        odom.pose.pose.position.x = 0.5 * i
        sent.append((px, 0.5 * i))
        pub_img.publish(img)
        pub_odom.publish(odom)
        _wait(lambda n=i + 1: min(rec.counts.values()) >= n)
    assert rec.partial_path.exists() and not out.exists()
    assert rec.shutdown() == out and not rec.partial_path.exists()
    got: dict[str, list[Any]] = {}
    with out.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _m, msg in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            got.setdefault(channel.topic, []).append(msg)
    images, odoms = got["/zed/zed_node/rgb/color/rect/image"], got["/odometry"]
    assert len(images) == len(odoms) == 5
    for msg, (px, _x) in zip(images, sent, strict=True):
        assert msg.encoding == "bgra8" and msg.header.frame_id == "zed_left_camera_frame_optical"
        np.testing.assert_array_equal(np.frombuffer(bytes(msg.data), np.uint8).reshape(6, 8, 4), px)
    assert [m.pose.pose.position.x for m in odoms] == [x for _, x in sent]
    assert odoms[0].child_frame_id == "body"


def test_a_recording_never_overwrites_and_names_a_bad_type(graph: Any, tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    out.write_bytes(b"earlier")
    with pytest.raises(ValueError, match="never overwritten"):
        McapRecorder(out, {"/odometry": "nav_msgs/msg/Odometry"}).setup(graph.create_node("r1"))
    assert out.read_bytes() == b"earlier"
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        McapRecorder(tmp_path / "b.mcap", {"/x": "Odometry"}).setup(graph.create_node("r2"))
