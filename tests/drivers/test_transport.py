"""The camera transport's pure parts: the Fast DDS profiles file, and the pre-flight's words
for a publisher that does not match and a kernel whose socket buffers cannot hold a frame."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from culvert_vision.ros2.drivers.transport import (
    PROFILES_ENV,
    PublisherQos,
    TransportConfig,
    check_publisher_qos,
    check_socket_buffers,
    fastdds_xml,
    frame_bytes,
    frames_of_rig,
    install_profiles_file,
    largest_frame_of,
    read_sysctl,
)

NS = {"d": "http://www.eprosima.com"}
FLIR = frame_bytes(2448, 2048, "bgr8")


def test_the_rigs_largest_frame_is_the_full_resolution_close_up() -> None:
    frames = frames_of_rig((1280, 720), (2448, 2048))
    assert largest_frame_of(frames) == FLIR == 15_040_512
    assert frame_bytes(1280, 720, "bgra8") == frame_bytes(1280, 720, "32FC1") == 3_686_400


@pytest.mark.parametrize("kind", ["shm", "udp"])
def test_the_profiles_file_sizes_the_transport_for_the_frames(kind: str) -> None:
    root = ET.fromstring(fastdds_xml(TransportConfig(kind=kind), FLIR))  # type: ignore[arg-type]
    descs = {
        d.findtext("d:transport_id", namespaces=NS): d
        for d in root.iterfind(".//d:transport_descriptor", NS)
    }
    part = root.find(".//d:participant", NS)
    assert part is not None and part.get("is_default_profile") == "true"
    used = [e.text for e in part.iterfind(".//d:userTransports/d:transport_id", NS)]
    assert part.findtext(".//d:useBuiltinTransports", namespaces=NS) == "false"
    if kind == "shm":
        assert used == ["culvert_shm", "culvert_udp"]
        seg = int(descs["culvert_shm"].findtext("d:segment_size", namespaces=NS) or 0)
        assert seg >= 4 * FLIR  # a keep-last history of frames fits, not the 512 kB default
    else:
        assert used == ["culvert_udp"] and "culvert_shm" not in descs
        rcv = int(descs["culvert_udp"].findtext("d:receiveBufferSize", namespaces=NS) or 0)
        assert rcv >= 4 * FLIR


def test_a_reliable_subscription_to_a_best_effort_publisher_names_both_fixes() -> None:
    msg = check_publisher_qos(
        "/flir_camera/image_raw",
        "reliable",
        [PublisherQos(reliable=False, depth=4)],
        triggered=True,
        largest_frame=FLIR,
        setting="devices.camera2.reliability",
    )
    assert "best effort" in msg and "devices.camera2.reliability: best_effort" in msg


def test_large_triggered_frames_are_never_subscribed_best_effort() -> None:
    kw = {"triggered": True, "setting": "devices.camera2.reliability"}
    pubs = [PublisherQos(reliable=True, depth=4)]
    bad = check_publisher_qos("/f/image_raw", "best_effort", pubs, largest_frame=FLIR, **kw)
    assert "Set devices.camera2.reliability: reliable" in bad
    assert check_publisher_qos("/f/image_raw", "reliable", pubs, largest_frame=FLIR, **kw) == ""
    # a thumbnail fits one datagram: best effort loses nothing a re-fire would not fetch
    assert (
        check_publisher_qos("/f/image_raw", "best_effort", pubs, largest_frame=30_000, **kw) == ""
    )
    assert "no publisher" in check_publisher_qos("/f/x", "reliable", [], largest_frame=1, **kw)


def test_udp_needs_rmem_max_for_the_frames_shm_does_not() -> None:
    udp, shm = TransportConfig(kind="udp"), TransportConfig(kind="shm")
    msg = check_socket_buffers(udp, FLIR, 212_992)
    assert "net.core.rmem_max is 212992" in msg and "sudo sysctl -w net.core.rmem_max=" in msg
    need = int(msg.split("net.core.rmem_max=")[1].split()[0])
    assert need >= 4 * FLIR
    assert check_socket_buffers(udp, FLIR, need) == ""
    assert check_socket_buffers(shm, FLIR, 212_992) == ""


def test_read_sysctl(tmp_path: Path) -> None:
    (tmp_path / "net" / "core").mkdir(parents=True)
    (tmp_path / "net" / "core" / "rmem_max").write_text("4194304\n")
    assert read_sysctl("net.core.rmem_max", tmp_path) == 4194304
    assert read_sysctl("net.core.nope", tmp_path) is None


def test_a_users_own_profiles_file_is_kept(tmp_path: Path) -> None:
    env: dict[str, str] = {}
    meta = install_profiles_file(TransportConfig(), FLIR, tmp_path, env)
    assert meta["users_own"] is False and all(env[k] == meta["profiles_file"] for k in PROFILES_ENV)
    assert Path(str(meta["profiles_file"])).read_text().startswith("<?xml")
    mine = {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/team/fastdds.xml"}
    meta = install_profiles_file(TransportConfig(), FLIR, tmp_path / "b", mine)
    assert meta["users_own"] is True and meta["profiles_file"] == "/etc/team/fastdds.xml"
    assert not (tmp_path / "b").exists()


def test_one_profiles_file_per_transport_however_many_runs(tmp_path: Path) -> None:
    """Every ``ros2 inspect`` / ``ros2 bridge`` writes its file into one shared folder: the
    same transport reuses one file (nothing piles up run after run), another gets its own."""
    paths = {
        str(install_profiles_file(TransportConfig(), FLIR, tmp_path, {})["profiles_file"])
        for _ in range(3)
    }
    udp = install_profiles_file(TransportConfig(kind="udp"), FLIR, tmp_path, {})["profiles_file"]
    assert len(paths) == 1 and udp not in paths
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        Path(p).name for p in (*paths, str(udp))
    )
