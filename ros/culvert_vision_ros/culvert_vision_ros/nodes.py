"""``ros2 run culvert_vision_ros <node> [flags] [--ros-args ...]``: the ``culvert-vision ros2``
commands as ROS executables. Flags are the CLI's (``--help`` lists them); ``--ros-args`` and
what follows are left to rclpy's own argument handling."""

from __future__ import annotations

import sys


def _run(command: str) -> None:
    try:
        from culvert_vision.cli.main import build_app
    except ImportError as exc:  # the library is a pip package, not part of the workspace
        sys.exit(
            f"culvert_vision_ros needs the culvert-vision package in this interpreter ({exc}); "
            "install it: python3 -m pip install 'culvert-vision[ros2]'"
        )
    args = sys.argv[1:]
    if "--ros-args" in args:
        args = args[: args.index("--ros-args")]
    build_app()(["ros2", command, *args], prog_name="culvert-vision")


def inspect() -> None:
    """The inspection mission against the robot's drivers (``culvert-vision ros2 inspect``)."""
    _run("inspect")


def bridge() -> None:
    """The simulator behind the robot's interfaces (``culvert-vision ros2 bridge``)."""
    _run("bridge")


def sim_mission() -> None:
    """Bridge and mission in one process (``culvert-vision ros2 sim-mission``)."""
    _run("sim-mission")
