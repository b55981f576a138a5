"""Record ROS 2 topics to MCAP the way ``ros2 bag record -s mcap`` does: the serialized CDR
bytes as they came off the wire, with ``ros2msg`` schemas (the message definition and its
dependencies, concatenated), so Foxglove, ``ros2 bag`` and ``mcap-ros2-support`` read it.

Life cycle: construct with the output path and the topics (topic name -> type name such as
``sensor_msgs/msg/Image``, or None to take the type its publishers advertise),
:meth:`McapRecorder.setup` on a node (creates raw subscriptions), let the graph spin,
:meth:`McapRecorder.shutdown` to finish the file. The file is written as
``<name>.partial`` and renamed when it is complete, so a crash leaves no half file that looks
whole (the partial one is still readable up to its last chunk).
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

#: The separator rosbag2 writes between a definition and each of its dependencies.
_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset(
    {"bool", "byte", "char", "float32", "float64", "string", "wstring"}
    | {f"{s}int{n}" for s in ("", "u") for n in (8, 16, 32, 64)}
)
_FIELD = re.compile(r"^([A-Za-z_][\w/]*)(?:<=\d+)?(\[[^\]]*\])?\s+\w+")
_CONSTANT = re.compile(r"^\S+\s+\w+\s*=")


def check_type_name(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` (or ``pkg/Type``) as (pkg, Type); ValueError naming the form."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(
        f"message type '{type_name}': expected 'pkg/msg/Type', e.g. sensor_msgs/msg/Image"
    )


def field_types(msg_text: str, pkg: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, as ``pkg/Type`` (pure).

    A bare type name refers to the message's own package; ``Header`` is ``std_msgs/Header``.
    """
    out: list[str] = []
    for raw in msg_text.splitlines():
        line = raw.split("#", 1)[0].strip()
        m = _FIELD.match(line)
        if m is None or _CONSTANT.match(line):
            continue  # a blank line, a comment or a constant (TYPE NAME=VALUE)
        base = m.group(1)
        if base in _PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        elif "/" not in base:
            base = f"{pkg}/{base}"
        if base not in out:
            out.append(base)
    return out


def concatenated_definition(type_name: str, read_msg: Callable[[str, str], str]) -> str:
    """The rosbag2 ``ros2msg`` schema text of ``type_name``: its ``.msg`` text, then each
    dependency (depth first, once) after a separator line and ``MSG: pkg/Type``.

    ``read_msg(pkg, Type)`` returns a ``.msg`` text; the function itself does no I/O.
    """
    pkg, name = check_type_name(type_name)
    root = read_msg(pkg, name)
    parts = [root.rstrip("\n")]
    seen: set[str] = set()
    stack = list(reversed(field_types(root, pkg)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dpkg, dname = dep.split("/")
        text = read_msg(dpkg, dname)
        parts.append(f"{_SEPARATOR}\nMSG: {dpkg}/{dname}\n{text.rstrip(chr(10))}")
        stack.extend(reversed([d for d in field_types(text, dpkg) if d not in seen]))
    return "\n".join(parts) + "\n"


def read_installed_msg(pkg: str, name: str) -> str:
    """A ``.msg`` file of this environment: ``<prefix>/share/<pkg>/msg/<name>.msg`` for each
    prefix on ``AMENT_PREFIX_PATH``, then the running environment's own prefix (where the
    PyPI wheels and our generated interfaces install)."""
    import os
    import sys

    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in [*prefixes, sys.prefix]:
        path = Path(prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise ValueError(
        f"no message definition {pkg}/msg/{name}.msg under {[*prefixes, sys.prefix]}; "
        "check the type name, or install its message package"
    )


class McapRecorder:
    """Raw subscriptions to ``topics`` written to ``path`` as ROS 2 MCAP."""

    def __init__(
        self,
        path: str | Path,
        topics: Mapping[str, str | None],
        *,
        read_msg: Callable[[str, str], str] = read_installed_msg,
    ) -> None:
        if not topics:
            raise ValueError("nothing to record: give at least one topic")
        self.path = Path(path)
        self.topics: dict[str, str | None] = dict(topics)
        self.skipped: list[str] = []
        self._read_msg = read_msg
        self._lock = threading.Lock()
        self._writer: Any = None
        self._file: Any = None
        self._channels: dict[str, int] = {}
        self._subs: list[Any] = []
        self._node: Any = None
        self.counts: dict[str, int] = dict.fromkeys(self.topics, 0)

    @property
    def partial_path(self) -> Path:
        return self.path.with_name(self.path.name + ".partial")

    def resolve_types(self, node: Any, timeout_s: float = 3.0) -> None:
        """Fill in the type of every topic given as None from the graph (what its publishers
        advertise), waiting up to ``timeout_s`` for them to be discovered; a topic still
        unknown then is dropped from the recording and named in :attr:`skipped`."""
        deadline = time.monotonic() + timeout_s
        while True:
            known = dict(node.get_topic_names_and_types())
            missing = [t for t, ty in self.topics.items() if ty is None and not known.get(t)]
            if not missing or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        for topic, type_name in list(self.topics.items()):
            if type_name is None:
                types = known.get(topic) or []
                if types:
                    self.topics[topic] = types[0]
                else:
                    del self.topics[topic]
                    del self.counts[topic]
                    self.skipped.append(topic)
        if not self.topics:
            raise ValueError(f"nothing to record: no publisher seen on {self.skipped}")

    def setup(self, node: Any) -> None:
        """Open the file, register a schema and channel per topic, subscribe raw."""
        if any(t is None for t in self.topics.values()):
            self.resolve_types(node)
        import importlib

        from mcap.writer import CompressionType, Writer
        from rclpy.qos import qos_profile_sensor_data

        if self.path.exists():
            raise ValueError(f"{self.path} exists; a recording is never overwritten")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.partial_path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="culvert-vision")
        for topic, type_name in self.topics.items():
            assert type_name is not None  # resolved above
            pkg, name = check_type_name(type_name)
            full = f"{pkg}/msg/{name}"
            schema_id = self._writer.register_schema(
                name=full,
                encoding="ros2msg",
                data=concatenated_definition(full, self._read_msg).encode(),
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=schema_id
            )
            sub = node.create_subscription(
                getattr(importlib.import_module(f"{pkg}.msg"), name),
                topic,
                lambda data, t=topic: self._on_message(t, data),
                qos_profile_sensor_data,
                raw=True,
            )
            self._subs.append(sub)
        self._node = node

    def _on_message(self, topic: str, data: bytes) -> None:
        now = time.time_ns()
        with self._lock:
            if self._writer is None:
                return
            self._writer.add_message(
                channel_id=self._channels[topic],
                log_time=now,
                publish_time=now,
                data=bytes(data),
                sequence=self.counts[topic],
            )
            self.counts[topic] += 1

    def shutdown(self) -> Path | None:
        """Stop recording, finish the file and move it into place; idempotent."""
        with self._lock:
            writer, self._writer = self._writer, None
        if writer is None:
            return None
        for sub in self._subs:
            if self._node is not None:
                self._node.destroy_subscription(sub)
        self._subs.clear()
        writer.finish()
        self._file.close()
        self.partial_path.replace(self.path)
        return self.path
