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
    # the mission codes against ports only: no sim, ros2, vlm (backends), app (condition: the
    # mosaic a tiled ROI's assessor sees, condition.mosaic)
    "mission": _CORE | {"perception", "planning", "runfolder", "condition"},
    # adapters at the rim: they implement the mission's ports
    "sim": _CORE | {"mission"},
    "robots": _CORE | {"mission"},
    "report": _CORE | {"runfolder", "condition"},
    # the rig study: the real planner on the simulator's generated scenes
    "study": _CORE | {"planning", "sim"},
    "archive": _CORE | {"runfolder", "condition", "report"},
    "export": _CORE | {"runfolder"},  # run folders for other tools (MCAP for Foxglove)
    # (robots: the pure safety checks the driver clients share with the SDK base)
    "ros2": _CORE | {"mission", "planning", "perception", "runfolder", "report", "app", "robots"},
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


# -- the archive: a thin web layer over its services, and no import cycle ----------------------
ARCHIVE = "culvert_vision.archive"
WEB = ARCHIVE + ".web"
#: Outside the web layer only the console script may import the web app, to serve it.
WEB_ENTRY = {"cli": {WEB + ".app"}}


def _is_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:])
    return (SRC / rel).with_suffix(".py").is_file() or (SRC / rel / "__init__.py").is_file()


def _archive_edges(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, archive module) this file imports: ``from a import b`` names ``a.b`` when that
    is a module; imports under ``if TYPE_CHECKING:`` are left out (they never run)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, *([node.module] if node.module else [])])
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.append((node.lineno, sub if _is_module(sub) else base))
    return [(n, m) for n, m in out if m.startswith(ARCHIVE + ".")]


def _archive_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in _sources():
        module = _module_of(path)
        if module.startswith(ARCHIVE + "."):
            graph[module] = {m for _, m in _archive_edges(path, module) if m != module}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (its modules in order, the first again at the end)."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)) is not None:
            return found
    return None


def test_no_import_cycle_between_modules_of_the_archive() -> None:
    cycle = _cycle(_archive_graph())
    assert cycle is None, "an import cycle in archive/: " + " -> ".join(cycle or [])


def test_only_the_web_layer_imports_archive_web() -> None:
    bad = []
    for path in _sources():
        module = _module_of(path)
        if module == WEB or module.startswith(WEB + "."):
            continue
        allowed = WEB_ENTRY.get(_layer(module), set())
        for line, imported in _imports(path, module):
            if (imported == WEB or imported.startswith(WEB + ".")) and imported not in allowed:
                bad.append(f"{path.relative_to(SRC.parent)}:{line}: {module} -> {imported}")
    assert not bad, "archive.web imported from outside the web layer (use archive.services):\n" + (
        "\n".join(bad)
    )


def test_the_archive_services_have_no_web_in_them() -> None:
    bad = []
    for path in sorted((SRC / "archive" / "services").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            bad += [
                f"{path.relative_to(SRC.parent)}:{node.lineno}: {n}"
                for n in names
                if n.split(".")[0] in {"fastapi", "starlette", "uvicorn"}
            ]
    assert not bad, "the services import the web framework:\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("files", "match"),
    [
        (  # the cycle issue 23 removed: gc -> staging -> importer -> gc, one import lazy
            {
                "gc.py": "def f():\n    from culvert_vision.archive.services.staging import S\n",
                "services/staging.py": "from culvert_vision.archive.importer import x\n",
                "importer.py": "from culvert_vision.archive import gc\n",
            },
            "import cycle in archive/",
        ),
        (
            {"store.py": "from culvert_vision.archive.web.context import CSP\n"},
            "outside the web layer",
        ),
    ],
)
def test_the_archive_checks_can_fail(
    tmp_path: Path, files: dict[str, str], match: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "culvert_vision"
    for pkg in ("", "archive", "archive/services", "archive/web"):
        (root / pkg).mkdir(parents=True, exist_ok=True)
        (root / pkg / "__init__.py").write_text("")
    (root / "archive" / "web" / "context.py").write_text("CSP = ''\n")
    for rel, text in files.items():
        (root / "archive" / rel).write_text(text)
    monkeypatch.setattr(__import__(__name__), "SRC", root)
    with pytest.raises(AssertionError, match=match):
        test_no_import_cycle_between_modules_of_the_archive()
        test_only_the_web_layer_imports_archive_web()
