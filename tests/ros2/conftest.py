"""ROS 2 tests: a real graph over Fast DDS on loopback, on a private domain id per run."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

try:
    import rclpy  # noqa: F401

    HAVE_RCLPY = True
    WHY = ""
except Exception as exc:  # ImportError, or a wheel's missing shared library
    HAVE_RCLPY = False
    WHY = f"rclpy is not importable ({exc}); install the extra: pip install -e '.[ros2]'"


def _domain_id() -> int:
    """One domain per test process (100..199), so parallel runs on one machine do not see each
    other: under pytest-xdist the workers of one run share the controller's pid and differ by
    their index (gw0, gw1, ...); a plain run takes its own pid."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw") and worker[2:].isdigit():
        n = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
        slots = 100 // n
        return 100 + (os.getppid() % slots) * n + int(worker[2:]) % n
    return 100 + os.getpid() % 100


DOMAIN_ID = _domain_id()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = str(item.fspath).replace(os.sep, "/")
        if "tests/ros2/" in path:
            item.add_marker(pytest.mark.ros2)
            if path.endswith("/test_drivers.py"):
                # Not yet explained, under heavy load (load average 13 on 2 cores), in the
                # resume after a fault, about 1 in 3 runs of this file: a "stall" of a robot
                # whose simulator runs 40x (4 sim s = 0.1 wall s, the watch's 0.3 wall s floor
                # then decides) and a fired frame that never came. One rerun, listed (-rR).
                item.add_marker(pytest.mark.flaky(reruns=1, reruns_delay=2))
            if not HAVE_RCLPY:
                item.add_marker(pytest.mark.skip(reason=WHY))


def _participants() -> set[str]:
    """The DDS participants alive in this process: Fast DDS runs one event thread per
    participant, named ``dds.ev.<participant id>`` (empty where /proc is not readable)."""
    names = set()
    for task in Path("/proc/self/task").glob("*/comm"):
        try:
            name = task.read_text().strip()
        except OSError:  # the thread ended meanwhile
            continue
        if name.startswith("dds.ev."):
            names.add(name)
    return names


@pytest.fixture(autouse=True)
def no_participant_outlives_its_test() -> Iterator[None]:
    """A graph closed by its test leaves nothing on the domain: a participant that lives on
    (a node kept alive by an action server or client that was not destroyed) stays
    discoverable, with servers that answer nobody, and slows discovery for every later test
    in this worker."""
    before = _participants()
    yield
    deadline = time.monotonic() + 5.0
    while (left := _participants() - before) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not left, f"DDS participant(s) still alive after the test: {sorted(left)}"


@pytest.fixture(scope="session")
def domain_id() -> int:
    return DOMAIN_ID


@pytest.fixture(scope="session")
def interfaces() -> None:
    """Build culvert-vision's action interfaces once per environment (about 20 s the first
    time, nothing after)."""
    from culvert_vision.ros2 import build_interfaces

    build_interfaces.ensure()


@pytest.fixture
def graph(interfaces: None) -> Iterator[object]:
    from culvert_vision.ros2.graph import RosGraph

    g = RosGraph(DOMAIN_ID)
    g.start()
    try:
        yield g
    finally:
        g.close()
