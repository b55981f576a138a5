"""The suite's order: the slowest files first.

``make test`` runs two pytest-xdist workers with ``--dist loadfile --no-loadscope-reorder``:
each file stays whole on one worker (module fixtures, one ROS 2 driver simulator a module)
and files are handed out in collection order as workers free up. Collected alphabetically,
the minute-long ROS 2 files came last, so one worker ran them while the other had finished:
a longest-first order ends both workers within a few seconds of each other. The list is a
hint measured with ``--durations=0`` (idle seconds, 2 cores): a file missing from it, or a
stale figure, changes only how well the two workers are balanced, never what runs.
"""

from __future__ import annotations

import pytest

#: test files slower than ~20 s in all (setup + call + teardown), slowest first
SLOWEST_FIRST = (
    "tests/ros2/test_drivers.py",
    "tests/archive/test_faults.py",
    "tests/ros2/test_colcon_package.py",
    "tests/ros2/test_sim_mission.py",
    "tests/ros2/test_revisit_over_ros2.py",
    "tests/test_defect_vocabulary.py",
    "tests/robots/test_spot_resume.py",
    "tests/ros2/test_control_msgs.py",
    "tests/ros2/test_full_resolution.py",
    "tests/archive/test_web_browser.py",
    "tests/archive/test_archive_load.py",
    "tests/archive/test_review_sums.py",
    "tests/study/test_study.py",
    "tests/ros2/test_ptu.py",
    "tests/ros2/test_bridge.py",
    "tests/perception/test_offline_learned.py",
)


def _rank(item: pytest.Item) -> int:
    path = item.nodeid.split("::", 1)[0]
    return SLOWEST_FIRST.index(path) if path in SLOWEST_FIRST else len(SLOWEST_FIRST)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # a stable sort by file: each file's tests stay together and in their order
    items.sort(key=_rank)
