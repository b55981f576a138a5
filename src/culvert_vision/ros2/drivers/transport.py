"""How large camera frames travel between a driver and the mission, and the checks of it.

A 5 MP Blackfly frame is 15 MB as ``bgr8``, a ZED HD720 colour frame 3.7 MB (``bgra8``) and
its ``32FC1`` depth as much again. Over UDP such a sample is hundreds of RTPS fragments; with
best effort one lost fragment loses the frame, and a re-fired trigger loses the next one the
same way. So (see the robot profile's ``transport`` block):

* close-ups subscribe **reliable** (the driver's ``image_transport`` publisher is reliable,
  keep-last): a lost fragment is re-sent, never the whole frame lost;
* ``kind: shm`` (driver and mission on one host, the shipped choice): Fast DDS shared memory
  with segments sized for the rig's frames (the default 512 kB segment overflows at once);
  ``kind: udp`` (a driver on another computer): UDP with socket buffers of several frames,
  which the kernel caps at ``net.core.rmem_max`` / ``wmem_max``.

Fast DDS data sharing (zero copy) needs bounded types; ``sensor_msgs/Image`` is unbounded, so
shared memory is the transport here. No ROS: the XML text and the checks are pure;
:func:`install_profiles_file` writes the file and points Fast DDS at it, which must happen
before the process's first participant (the ROS 2 commands do it first thing).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import MutableMapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

#: bytes per pixel of the encodings the drivers publish (``images.RAW_ENCODINGS``' sizes)
BYTES_PER_PIXEL = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "32FC1": 4, "16UC1": 2}

#: frames of room in a segment or socket buffer: a keep-last history of a few, and the next
RECEIVE_FRAMES = 4
#: a sample larger than one UDP datagram is fragmented (what best effort cannot afford)
UDP_DATAGRAM_BYTES = 65_000
PROFILES_ENV = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


@dataclass(frozen=True)
class TransportConfig:
    """The profile's ``transport`` block."""

    kind: Literal["shm", "udp"] = "shm"
    segment_mb: float | None = None  # shm: None: RECEIVE_FRAMES x the largest frame
    socket_buffer_mb: float | None = None  # udp: None: RECEIVE_FRAMES x the largest frame

    def check(self) -> None:
        if self.kind not in ("shm", "udp"):
            raise ValueError(f"kind must be shm or udp, got {self.kind!r}")
        for n in ("segment_mb", "socket_buffer_mb"):
            v = getattr(self, n)
            if v is not None and not v > 0:
                raise ValueError(f"{n} must be > 0, got {v}")


def frame_bytes(width: int, height: int, encoding: str) -> int:
    """Bytes of one frame of ``encoding`` (unknown encodings count 4 bytes a pixel)."""
    return int(width) * int(height) * BYTES_PER_PIXEL.get(encoding, 4)


def buffer_bytes(cfg: TransportConfig, largest_frame: int) -> int:
    """The shared-memory segment (shm) or the socket buffer (udp) to ask for."""
    mb = cfg.segment_mb if cfg.kind == "shm" else cfg.socket_buffer_mb
    if mb is not None:
        return int(mb * 1e6)
    return RECEIVE_FRAMES * int(largest_frame) + 1_000_000


def fastdds_xml(cfg: TransportConfig, largest_frame: int) -> str:
    """A Fast DDS profiles file whose default participant uses the transport of ``cfg``
    (UDP stays for discovery and for other hosts; shm carries the frames on this one)."""
    size = buffer_bytes(cfg, largest_frame)
    udp_buf = size if cfg.kind == "udp" else 4_000_000
    shm = (
        "      <transport_descriptor>\n"
        "        <transport_id>culvert_shm</transport_id>\n"
        "        <type>SHM</type>\n"
        f"        <segment_size>{size}</segment_size>\n"
        "      </transport_descriptor>\n"
        if cfg.kind == "shm"
        else ""
    )
    ids = (["culvert_shm"] if cfg.kind == "shm" else []) + ["culvert_udp"]
    users = "".join(f"          <transport_id>{i}</transport_id>\n" for i in ids)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f"<!-- culvert-vision: transport {cfg.kind}, frames up to {largest_frame} bytes -->\n"
        '<dds xmlns="http://www.eprosima.com">\n'
        "  <profiles>\n"
        "    <transport_descriptors>\n"
        f"{shm}"
        "      <transport_descriptor>\n"
        "        <transport_id>culvert_udp</transport_id>\n"
        "        <type>UDPv4</type>\n"
        f"        <sendBufferSize>{udp_buf}</sendBufferSize>\n"
        f"        <receiveBufferSize>{udp_buf}</receiveBufferSize>\n"
        "      </transport_descriptor>\n"
        "    </transport_descriptors>\n"
        '    <participant profile_name="culvert_vision" is_default_profile="true">\n'
        "      <rtps>\n"
        "        <useBuiltinTransports>false</useBuiltinTransports>\n"
        "        <userTransports>\n"
        f"{users}"
        "        </userTransports>\n"
        "      </rtps>\n"
        "    </participant>\n"
        "  </profiles>\n"
        "</dds>\n"
    )


def read_sysctl(name: str, root: Path = Path("/proc/sys")) -> int | None:
    """An integer kernel setting (``net.core.rmem_max``), None where unreadable."""
    try:
        return int((root / name.replace(".", "/")).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def check_socket_buffers(cfg: TransportConfig, largest_frame: int, rmem_max: int | None) -> str:
    """'' when UDP can hold a frame, else what to change. Only ``kind: udp`` depends on
    the kernel's cap; shared memory does not (discovery's small datagrams fit any buffer)."""
    if cfg.kind != "udp" or rmem_max is None:
        return ""
    need = buffer_bytes(cfg, largest_frame)
    if rmem_max >= need:
        return ""
    return (
        f"net.core.rmem_max is {rmem_max} bytes but a frame is {largest_frame} bytes "
        f"(the profile asks {need} for {RECEIVE_FRAMES} frames): the kernel caps the socket "
        f"buffer and a frame's fragments overflow it. Run 'sudo sysctl -w "
        f"net.core.rmem_max={need} net.core.wmem_max={need}' (persist it in "
        "/etc/sysctl.d/), or, with the driver on this host, set transport.kind: shm"
    )


@dataclass(frozen=True)
class PublisherQos:
    """What one matched publisher offers (from the graph's endpoint info)."""

    reliable: bool
    depth: int


def check_publisher_qos(
    topic: str,
    ours: str,
    publishers: list[PublisherQos],
    *,
    triggered: bool,
    largest_frame: int,
    setting: str,
) -> str:
    """'' when the subscription ``ours`` (``reliable``/``best_effort``) gets frames from the
    publishers as the mission needs them, else what to change (``setting`` is the profile key,
    ``devices.camera2.reliability``)."""
    if not publishers:
        return f"no publisher on {topic} (is the driver running?)"
    if ours == "reliable" and not any(p.reliable for p in publishers):
        return (
            f"the publisher on {topic} is best effort, and a reliable subscription never "
            f"matches it: make the driver publish reliable (image_transport's default), or set "
            f"{setting}: best_effort"
        )
    if ours == "best_effort" and triggered and largest_frame > UDP_DATAGRAM_BYTES:
        return (
            f"{topic} carries triggered frames of {largest_frame / 1e6:.1f} MB subscribed best "
            f"effort: one lost fragment loses the close-up, and firing again loses the next "
            f"the same way. Set {setting}: reliable"
        )
    return ""


def describe(cfg: TransportConfig, largest_frame: int) -> str:
    size = buffer_bytes(cfg, largest_frame)
    what = "shared-memory segment" if cfg.kind == "shm" else "UDP socket buffers"
    return (
        f"{cfg.kind}: {what} of {size / 1e6:.1f} MB for frames up to {largest_frame / 1e6:.1f} MB"
    )


def largest_frame_of(sizes: list[tuple[int, int, str]]) -> int:
    """The largest of (width, height, encoding) frames, bytes (0 for none)."""
    return max((frame_bytes(w, h, e) for w, h, e in sizes), default=0)


def frames_of_rig(
    camera1: tuple[int, int], camera2: tuple[int, int], camera2_encoding: str = "bgr8"
) -> list[tuple[int, int, str]]:
    """The rig's frames as the drivers publish them: the ZED's ``bgra8`` and ``32FC1``, the
    Blackfly's ``camera2_encoding`` (``bgr8`` demosaiced on the camera, the largest)."""
    (w1, h1), (w2, h2) = camera1, camera2
    return [(w1, h1, "bgra8"), (w1, h1, "32FC1"), (w2, h2, camera2_encoding)]


def install_profiles_file(
    cfg: TransportConfig,
    largest_frame: int,
    directory: Path,
    env: MutableMapping[str, str] | None = None,
) -> dict[str, object]:
    """Write :func:`fastdds_xml` to ``directory/fastdds-profiles-<digest>.xml`` and name it
    in the Fast DDS variables of ``env`` (the process's environment), unless the user has
    named a profiles file of their own, which is kept. Returns what was used, for the journal.

    The name is the text's digest, written atomically: processes with the same transport
    share one file (a driver and its mission, every later run), so a shared ``directory``
    holds one file per configuration, not one per run, and the path a run journals stays
    readable after it."""
    env = os.environ if env is None else env
    own = next((env[k] for k in PROFILES_ENV if env.get(k)), None)
    meta: dict[str, object] = {
        "kind": cfg.kind,
        "largest_frame_bytes": int(largest_frame),
        "buffer_bytes": buffer_bytes(cfg, largest_frame),
    }
    if own:
        return meta | {"profiles_file": own, "users_own": True}
    xml = fastdds_xml(cfg, largest_frame)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"fastdds-profiles-{hashlib.sha256(xml.encode()).hexdigest()[:16]}.xml"
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text(xml, encoding="utf-8")
    os.replace(tmp, path)  # a process reading it meanwhile never sees half a file
    for k in PROFILES_ENV:
        env[k] = str(path)
    return meta | {"profiles_file": str(path), "users_own": False}


__all__ = [
    "PROFILES_ENV",
    "PublisherQos",
    "TransportConfig",
    "buffer_bytes",
    "check_publisher_qos",
    "check_socket_buffers",
    "describe",
    "fastdds_xml",
    "frame_bytes",
    "frames_of_rig",
    "install_profiles_file",
    "largest_frame_of",
    "read_sysctl",
]
