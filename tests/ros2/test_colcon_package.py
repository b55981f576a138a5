"""The ROS packages build in a colcon workspace (colcon from PyPI, this environment's ROS 2
wheels as the underlay) and their executables run after sourcing the workspace."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ROS_PKG = ROOT / "ros" / "culvert_vision_ros"
INTERFACES = ROOT / "src" / "culvert_vision" / "ros2" / "interfaces" / "culvert_vision_interfaces"


def test_package_manifests_are_valid_and_versioned_with_the_project() -> None:
    from catkin_pkg.package import parse_package

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    for folder, build_type in ((ROS_PKG, "ament_python"), (INTERFACES, "ament_cmake")):
        pkg = parse_package(str(folder / "package.xml"))
        pkg.validate()
        assert pkg.get_build_type() == build_type
        assert pkg.version == version, f"{folder.name}: bump package.xml with pyproject.toml"


def test_every_executable_is_a_culvert_vision_ros2_command() -> None:
    from typer.main import get_command

    from culvert_vision.cli.main import build_app

    tree = ast.parse((ROS_PKG / "culvert_vision_ros" / "nodes.py").read_text())
    calls = {
        f.name: f.body[-1].value.args[0].value  # type: ignore[attr-defined]
        for f in tree.body
        if isinstance(f, ast.FunctionDef) and not f.name.startswith("_")
    }
    ros2 = get_command(build_app()).commands["ros2"]  # type: ignore[attr-defined]
    assert calls and set(calls.values()) <= set(ros2.commands), calls


@pytest.mark.slow
def test_colcon_builds_the_workspace_and_ros2_run_finds_the_nodes(tmp_path: Path) -> None:
    pytest.importorskip("colcon_core", reason="needs colcon (pip install colcon-common-extensions)")
    colcon = Path(sys.prefix) / "bin" / "colcon"
    if not colcon.exists():
        pytest.skip(f"{colcon} not found")
    from culvert_vision.ros2 import build_interfaces

    build_interfaces.ensure()  # the same CMake fix-ups of the PyPI wheels colcon relies on
    src = tmp_path / "ws" / "src"
    src.mkdir(parents=True)
    for pkg in (ROS_PKG, INTERFACES):
        shutil.copytree(pkg, src / pkg.name)
    env = {
        **os.environ,
        "PATH": f"{Path(sys.prefix) / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
        "AMENT_PREFIX_PATH": sys.prefix,
        "CMAKE_PREFIX_PATH": sys.prefix,
    }
    build = subprocess.run(
        [
            str(colcon),
            "build",
            "--cmake-args",
            f"-DPython3_EXECUTABLE={sys.executable}",
            # the PyPI wheels' include-path fix (a ROS installation needs none)
            f"-DCMAKE_PROJECT_INCLUDE={build_interfaces.interfaces_dir() / 'pypi_wheels.cmake'}",
            "-DBUILD_TESTING=OFF",
        ],
        cwd=tmp_path / "ws",
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    script = (
        ". install/local_setup.sh && "
        "install/culvert_vision_ros/lib/culvert_vision_ros/inspect --help && "
        f"{sys.executable} -c 'from culvert_vision_interfaces.action import InspectWaypoint' && "
        f'{sys.executable} -c "from ament_index_python.packages import '
        "get_package_share_directory as g; print(g('culvert_vision_ros'))\""
    )
    run = subprocess.run(
        ["sh", "-c", script],
        cwd=tmp_path / "ws",
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "culvert-vision ros2 inspect" in run.stdout
    assert str(tmp_path / "ws" / "install" / "culvert_vision_ros") in run.stdout
