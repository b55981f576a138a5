"""Dependencies point inward: every import of ``culvert_vision`` in ``src`` (module level and
inside functions) is checked against the allowed layer graph below, and string imports of our
own modules (``importlib.import_module("culvert_vision...")``) are refused: mypy cannot see
them. A failure names the importing module, the line and the edge that is not allowed."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "culvert_vision"

_BASE = {"errors", "seeding", "__init__"}  # leaf modules (and __version__) for all but geometry
_CORE = _BASE | {"geometry", "core", "config"}

#: layer -> the layers it may import. Inner layers first; a layer always imports itself.
ALLOWED: dict[str, set[str]] = {
    # the pure core
    "geometry": set(),  # imports nothing of ours
    "errors": set(),
    "seeding": set(),
    "core": {"geometry"},  # ports and shared types
    "config": {"geometry", "errors"},
    "planning": _CORE,
    "perception": _CORE,
    "vlm": _CORE,  # prompts, parsing, the HTTP backends; never perception, mission, sim
    "runfolder": _CORE,  # the run folder's format, below everything that reads or writes it
    "condition": _CORE | {"runfolder"},
    # the mission codes against ports only: no sim, ros2, vlm (backends), app
    "mission": _CORE | {"perception", "planning", "runfolder"},
    # adapters at the rim: they implement the mission's ports
    "sim": _CORE | {"mission"},
    "robots": _CORE | {"mission"},
    "report": _CORE | {"runfolder", "condition"},
    # the rig study: the real planner on the simulator's generated scenes
    "study": _CORE | {"planning", "sim"},
    "archive": _CORE | {"runfolder", "condition", "report"},
    "export": _CORE | {"runfolder"},  # run folders for other tools (MCAP for Foxglove)
    "ros2": _CORE | {"mission", "planning", "perception", "runfolder", "report", "app"},
    # the composition root wires every adapter (their factories import them locally)
    "app": _CORE
    | {"perception", "planning", "vlm", "runfolder", "mission", "sim", "robots", "ros2"},
    # the console script sees everything
    "cli": {*_CORE, "perception", "planning", "vlm", "runfolder", "condition", "mission"}
    | {"sim", "robots", "report", "archive", "export", "ros2", "app", "study"},
    "__init__": set(),
}

STRING_IMPORTERS = {("importlib", "import_module"), ("builtins", "__import__")}


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _module_of(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1] if len(parts) > 2 else [parts[0], "__init__"]
    return ".".join(parts)


def _imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported culvert_vision module) for every import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, *([node.module] if node.module else [])])
            else:
                name = node.module or ""
            out.append((node.lineno, name))
    return [(n, m) for n, m in out if m == "culvert_vision" or m.startswith("culvert_vision.")]


def _string_imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and node.args):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
        arg = node.args[0]
        if (
            name in {"import_module", "__import__"}
            and isinstance(arg, ast.Constant)
            and isinstance(arg.value, str)
            and arg.value.startswith("culvert_vision")
        ):
            found.append((node.lineno, arg.value))
    return found


def _sources() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def test_every_layer_of_the_source_tree_is_in_the_graph() -> None:
    layers = {_layer(_module_of(p)) for p in _sources()}
    assert layers <= set(ALLOWED), f"add these to ALLOWED: {sorted(layers - set(ALLOWED))}"


def test_no_dependency_points_outward() -> None:
    bad = []
    for path in _sources():
        module = _module_of(path)
        here = _layer(module)
        for line, imported in _imports(path, module):
            there = _layer(imported)
            if there != here and there not in ALLOWED.get(here, set()):
                bad.append(f"{path.relative_to(SRC.parent)}:{line}: {here} -> {there} ({imported})")
    assert not bad, "imports that point outward:\n" + "\n".join(bad)


def test_no_string_imports_of_our_modules() -> None:
    bad = [
        f"{p.relative_to(SRC.parent)}:{line}: {name}"
        for p in _sources()
        for line, name in _string_imports(p)
    ]
    assert not bad, "string imports (mypy cannot see them):\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("source", "edge"),
    [
        ("from culvert_vision.sim.robot import SimBase\n", "mission -> sim"),
        ("def f():\n    from culvert_vision.app import vlm\n", "mission -> app"),
        ("from ..vlm.backends import openai_api\n", "mission -> vlm"),
    ],
)
def test_the_walk_sees_module_level_local_and_relative_imports(
    tmp_path: Path, source: str, edge: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The checker itself: an outward import at module level, inside a function or relative
    is found (so the test above can fail)."""
    root = tmp_path / "culvert_vision"
    (root / "mission").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "mission" / "__init__.py").write_text("")
    (root / "mission" / "bad.py").write_text(source)
    monkeypatch.setattr(__import__(__name__), "SRC", root)
    with pytest.raises(AssertionError, match=edge):
        test_no_dependency_points_outward()


def test_the_walk_sees_string_imports(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "culvert_vision"
    root.mkdir()
    (root / "x.py").write_text("import importlib\nimportlib.import_module('culvert_vision.sim')\n")
    monkeypatch.setattr(__import__(__name__), "SRC", root)
    with pytest.raises(AssertionError, match=r"culvert_vision\.sim"):
        test_no_string_imports_of_our_modules()
