"""Build the ROS 2 action interfaces of culvert-vision from the project's own files.

The ``culvert_vision_interfaces`` package (``ros2/interfaces/culvert_vision_interfaces``: two
``.action`` files, a ``package.xml`` and a ``CMakeLists.txt``) is generated with plain CMake and
the rosidl generators that the ``[ros2]`` extra installs from PyPI, and installed into the
running environment's prefix (``sys.prefix``) beside the ROS wheels, so it loads exactly like
them: libraries in ``<prefix>/lib`` (which the wheels' bootstrapper puts on
``LD_LIBRARY_PATH``), Python code in site-packages, the ament index in ``<prefix>/share``.

The build runs once per environment (about 20 s on two cores), on first use or with
``culvert-vision ros2 build-interfaces``; a digest of the interface files is stored beside the
installed package, so an edited ``.action`` file triggers a rebuild and nothing else does.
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
_STAMP = "culvert_vision.sha256"


class InterfaceBuildError(RuntimeError):
    """The interface package could not be built; the message says why and what to do."""


def source_dir() -> Path:
    """The interface package's sources inside this Python package."""
    return Path(__file__).resolve().parent / "interfaces" / PACKAGE


def source_digest(src: Path | None = None) -> str:
    """sha256 over the interface package's files (names and contents), in a stable order."""
    src = src or source_dir()
    h = hashlib.sha256()
    for p in sorted(q for q in src.rglob("*") if q.is_file()):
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
    src = source_dir()
    need = ["package.xml", "CMakeLists.txt", "action/InspectWaypoint.action"]
    if not all((src / n).is_file() for n in need):
        raise InterfaceBuildError(
            f"the interface sources are missing from {src}: install culvert-vision from a "
            "clone (pip install -e '.[ros2]'), or a wheel that ships ros2/interfaces/"
        )
    missing = [t for t in ("cmake", "make", "cc", "c++") if _which(t) is None]
    if missing:
        raise InterfaceBuildError(
            f"building the ROS 2 interfaces needs {', '.join(missing)} on PATH "
            "(Debian: apt-get install cmake build-essential)"
        )
    if not (prefix / "share" / "rosidl_default_generators").is_dir():
        raise InterfaceBuildError(
            f"the rosidl generators are not installed in {prefix}: "
            "pip install 'culvert-vision[ros2]'"
        )
    if not os.access(prefix, os.W_OK):
        raise InterfaceBuildError(
            f"cannot write to the environment {prefix}; build the interfaces in a virtual "
            "environment you own (python -m venv .venv)"
        )


def build(prefix: Path | None = None, *, log: Callable[[str], None] | None = None) -> Path:
    """Configure, build and install the interface package into ``prefix`` (default: this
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
    steps = [
        [
            "cmake",
            "-S",
            str(source_dir()),
            "-B",
            str(work / "build"),
            f"-DCMAKE_INSTALL_PREFIX={prefix}",
            f"-DPython3_EXECUTABLE={sys.executable}",
            f"-DPython3_INCLUDE_DIR={include}",
            "-DBUILD_TESTING=OFF",
            "-DCMAKE_BUILD_TYPE=Release",
        ],
        ["cmake", "--build", str(work / "build")],
        ["cmake", "--install", str(work / "build")],
    ]
    log_path = work / "build.log"
    with log_path.open("w") as out:
        for cmd in steps:
            if log:
                log(" ".join(cmd[:3]))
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


def load_actions() -> ModuleType:
    """``culvert_vision_interfaces.action`` (InspectWaypoint, VisitViewpoint), built first if
    needed."""
    ensure()
    return importlib.import_module(f"{PACKAGE}.action")
