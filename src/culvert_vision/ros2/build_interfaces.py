"""Build the ROS 2 interface packages culvert-vision needs from the project's own files.

Three packages live in ``ros2/interfaces/`` (each a ``package.xml``, a ``CMakeLists.txt`` and its
``.msg``/``.action`` files):

* ``culvert_vision_interfaces``: our own actions (InspectWaypoint, VisitViewpoint, MoveAxial);
* ``control_msgs`` (FollowJointTrajectory and its tolerance messages) and ``spot_msgs`` (the
  Trajectory action): upstream's definitions, pinned and with their licences (``UPSTREAM.md``
  in each), under upstream's package and type names, so they match the drivers on the wire
  (a ros2_control joint_trajectory_controller, spot_ros2). PyPI has neither package.

They are generated with plain CMake and the rosidl generators that the ``[ros2]`` extra
installs from PyPI, and installed into the running environment's prefix (``sys.prefix``) beside
the ROS wheels, so they load exactly like them: libraries in ``<prefix>/lib`` (which the
wheels' bootstrapper puts on ``LD_LIBRARY_PATH``), Python code in site-packages, the ament
index in ``<prefix>/share``. The wheels' one defect (CMake targets naming the build machine's
include paths) is corrected by ``pypi_wheels.cmake``, injected into each build; the packages'
own CMakeLists stay as a colcon build on a ROS installation wants them.

The build runs once per environment (about a minute on two cores), on first use or with
``culvert-vision ros2 build-interfaces``; one digest over all the interface files is stored
beside the installed packages, so an edited file triggers a rebuild and nothing else does.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

PACKAGE = "culvert_vision_interfaces"
#: Built in this order into one prefix (none depends on another).
PACKAGES = ("culvert_vision_interfaces", "control_msgs", "spot_msgs")
_STAMP = "culvert_vision.sha256"
_WHEEL_FIX = "pypi_wheels.cmake"


class InterfaceBuildError(RuntimeError):
    """The interface package could not be built; the message says why and what to do."""


def interfaces_dir() -> Path:
    """The folder of all interface packages inside this Python package."""
    return Path(__file__).resolve().parent / "interfaces"


def source_dir(package: str = PACKAGE) -> Path:
    """One interface package's sources inside this Python package."""
    return interfaces_dir() / package


def source_digest(src: Path | None = None) -> str:
    """sha256 over the files (names and contents) of every package in ``PACKAGES`` and the
    wheel fix, in a stable order; ``src`` is the interfaces folder (default: the shipped one)."""
    src = src or interfaces_dir()
    files = [src / _WHEEL_FIX]
    for pkg in PACKAGES:
        files += sorted(q for q in (src / pkg).rglob("*") if q.is_file())
    h = hashlib.sha256()
    for p in files:
        h.update(p.relative_to(src).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def _stamp_path(prefix: Path) -> Path:
    return prefix / "share" / PACKAGE / _STAMP


def installed_digest(prefix: Path | None = None) -> str | None:
    """The digest of the interface files the installed package was built from, or None."""
    p = _stamp_path(Path(prefix or sys.prefix))
    return p.read_text().strip() if p.is_file() else None


def is_current(prefix: Path | None = None) -> bool:
    """Whether the installed interfaces were built from the current interface files."""
    return installed_digest(prefix) == source_digest()


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock file, so concurrent first uses build once."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _tool_path() -> str:
    """PATH with this environment's own bin first: the ``cmake`` wheel of the extra lives there
    even when the venv is not activated (``.venv/bin/python -m pytest``)."""
    return os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])


def _which(tool: str) -> str | None:
    return shutil.which(tool, path=_tool_path())


def _check_tools(prefix: Path) -> None:
    src = interfaces_dir()
    need = [_WHEEL_FIX] + [f"{p}/{n}" for p in PACKAGES for n in ("package.xml", "CMakeLists.txt")]
    if not all((src / n).is_file() for n in need):
        raise InterfaceBuildError(
            f"the interface sources are missing from {src}: install culvert-vision from a "
            "clone (pip install -e '.[ros2]'), or a wheel that ships ros2/interfaces/ "
            "(pip install 'culvert-vision[ros2]')"
        )
    missing = [t for t in ("cmake", "make", "cc", "c++") if _which(t) is None]
    if missing:
        raise InterfaceBuildError(
            f"building the ROS 2 interfaces needs {', '.join(missing)} on PATH "
            "(Debian: apt-get install cmake build-essential)"
        )
    if not (prefix / "share" / "rosidl_default_generators").is_dir():
        raise InterfaceBuildError(
            f"the rosidl generators are not installed in {prefix}: the [ros2] extra brings "
            "them: pip install 'culvert-vision[ros2]' (in a checkout: pip install -e '.[ros2]')"
        )
    if not os.access(prefix, os.W_OK):
        raise InterfaceBuildError(
            f"cannot write to the environment {prefix}; build the interfaces in a virtual "
            "environment you own (python -m venv .venv)"
        )


def build(prefix: Path | None = None, *, log: Callable[[str], None] | None = None) -> Path:
    """Configure, build and install every interface package into ``prefix`` (default: this
    environment). Returns the prefix. Raises :class:`InterfaceBuildError` with the tail of the
    build log on failure (the build folder is kept and named then)."""
    prefix = Path(prefix or sys.prefix).resolve()
    _check_tools(prefix)
    work = Path(tempfile.mkdtemp(prefix="culvert-vision-ros2-build-"))
    env = dict(os.environ)
    env["PATH"] = _tool_path()
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        env[var] = os.pathsep.join(p for p in (str(prefix), env.get(var, "")) if p)
    env.setdefault("CMAKE_BUILD_PARALLEL_LEVEL", str(os.cpu_count() or 2))
    include = sysconfig.get_paths()["include"]
    steps: list[list[str]] = []
    for pkg in PACKAGES:
        b = str(work / "build" / pkg)
        steps += [
            [
                "cmake",
                "-S",
                str(source_dir(pkg)),
                "-B",
                b,
                f"-DCMAKE_INSTALL_PREFIX={prefix}",
                f"-DCMAKE_PROJECT_INCLUDE={interfaces_dir() / _WHEEL_FIX}",
                f"-DPython3_EXECUTABLE={sys.executable}",
                f"-DPython3_INCLUDE_DIR={include}",
                "-DBUILD_TESTING=OFF",
                "-DCMAKE_BUILD_TYPE=Release",
            ],
            ["cmake", "--build", b],
            ["cmake", "--install", b],
        ]
    log_path = work / "build.log"
    with log_path.open("w") as out:
        for cmd in steps:
            if log:
                log(" ".join(cmd[:3]) + f"  ({Path(cmd[2]).name})")
            out.write("$ " + " ".join(cmd) + "\n")
            out.flush()
            rc = subprocess.run(cmd, env=env, stdout=out, stderr=subprocess.STDOUT).returncode
            if rc != 0:
                tail = log_path.read_text(errors="replace").splitlines()[-25:]
                raise InterfaceBuildError(
                    f"'{' '.join(cmd[:3])}' failed (exit {rc}); build log {log_path}:\n"
                    + "\n".join(tail)
                )
    _stamp_path(prefix).write_text(source_digest() + "\n")
    shutil.rmtree(work, ignore_errors=True)
    importlib.invalidate_caches()
    return prefix


def ensure(
    prefix: Path | None = None, *, force: bool = False, log: Callable[[str], None] | None = None
) -> Path:
    """Build the interfaces unless the installed ones are current. Returns the prefix."""
    prefix = Path(prefix or sys.prefix).resolve()
    if not force and is_current(prefix):
        return prefix
    with _locked(prefix / "share" / f".{PACKAGE}.lock"):
        if force or not is_current(prefix):  # another process may have built it meanwhile
            build(prefix, log=log)
    return prefix


def load_actions(package: str = PACKAGE) -> ModuleType:
    """``<package>.action``: ours (InspectWaypoint, VisitViewpoint, MoveAxial) by default,
    ``control_msgs`` (FollowJointTrajectory) or ``spot_msgs`` (Trajectory); built first if
    needed."""
    if package not in PACKAGES:
        raise ValueError(f"unknown interface package {package!r}; built are {PACKAGES}")
    ensure()
    return importlib.import_module(f"{package}.action")
