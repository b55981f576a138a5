"""The wheel with no extras, in a fresh virtual environment (no system site-packages): every
command that needs an extra exits 2 naming the extra and the install commands (issue 25).

Slow (about 20 s with a warm wheel cache): the core dependencies come from PyPI once into a
wheel cache (``$CULVERT_VISION_WHEEL_CACHE``, default ``~/.cache/culvert-vision/wheelhouse``)
and are installed from there without byte-compiling."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
PIP = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
# the wheel's code, never the checkout's: a PYTHONPATH to src/ would satisfy the install
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def _wheelhouse() -> Path:
    default = Path.home() / ".cache" / "culvert-vision" / "wheelhouse"
    return Path(os.environ.get("CULVERT_VISION_WHEEL_CACHE", default))


@pytest.fixture(scope="module")
def bare_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ``culvert-vision`` script of a fresh venv holding the wheel and its core deps."""
    tmp = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [*PIP, "wheel", "--no-deps", "-w", str(tmp), str(ROOT)],  # build deps as pyproject says
        check=True,
        capture_output=True,
        env=ENV,
    )
    (wheel,) = tmp.glob("culvert_vision-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, env=ENV)
    house = _wheelhouse()
    install = [*PIP, "--python", str(venv / "bin" / "python"), "install", "--no-compile"]
    offline = [*install, "--no-index", "--find-links", str(house), str(wheel)]
    if subprocess.run(offline, capture_output=True, env=ENV).returncode != 0:
        house.mkdir(parents=True, exist_ok=True)  # first run, or new core deps: from PyPI
        # pip keeps a copy of the wheel it resolved from; a stale one (same name and version,
        # older dependencies) would be taken for this one and its new deps never fetched
        for old in house.glob("culvert_vision-*.whl"):
            old.unlink()
        subprocess.run([*PIP, "download", "-d", str(house), str(wheel)], check=True, env=ENV)
        for copy in house.glob("culvert_vision-*.whl"):
            copy.unlink()
        subprocess.run(offline, check=True, env=ENV)
    return venv / "bin" / "culvert-vision"


COMMANDS = [
    ("archive", ["archive", "init", "--db", "sqlite:///a.db"]),
    ("archive", ["archive", "serve"]),
    ("ros2", ["ros2", "sim-mission", "--scene", "smoke"]),
    ("ros2", ["ros2", "build-interfaces"]),
    ("spot", ["spot", "check", "--host", "127.0.0.1"]),
    ("spot", ["spot", "stand-in"]),
    ("mcap", ["export", "mcap", "."]),
    ("vlm", ["propose", "frame.png", "--vlm", "openai"]),
]


def test_the_bare_wheel_has_no_extras(bare_install: Path) -> None:
    py = bare_install.parent / "python"
    for mod in ("sqlalchemy", "rclpy", "bosdyn", "foxglove", "openai"):
        r = subprocess.run([str(py), "-c", f"import {mod}"], capture_output=True, env=ENV)
        assert r.returncode != 0, f"{mod} is importable in the bare venv"


@pytest.mark.parametrize(("extra", "argv"), COMMANDS, ids=[" ".join(c[1][:2]) for c in COMMANDS])
def test_a_command_names_its_missing_extra(
    bare_install: Path, extra: str, argv: list[str], tmp_path: Path
) -> None:
    from PIL import Image

    Image.new("RGB", (32, 32)).save(tmp_path / "frame.png")
    env = {**ENV, "COLUMNS": "400", "OPENAI_API_KEY": "sk-test-not-a-key"}
    r = subprocess.run(
        [str(bare_install), *argv], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    text = " ".join((r.stdout + r.stderr).split())
    assert r.returncode == 2, text
    assert "Traceback" not in text
    assert f"needs the [{extra}] extra" in text
    assert f"pip install 'culvert-vision[{extra}]'" in text
    assert f"pip install -e '.[{extra}]'" in text
