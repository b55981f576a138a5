"""No function in ``src`` is longer than 120 lines (from its ``def`` to its last line): a
function that runs several stages is split into named ones. Generated migrations are exempt."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "culvert_vision"
MAX_LINES = 120

#: Generated code: Alembic's migrations are written once and never edited.
GENERATED = ("archive/migrations/versions/",)

#: Functions allowed over the limit, with the reason; empty: every function is split.
PENDING: frozenset[tuple[str, str]] = frozenset()


def long_functions(root: Path, limit: int = MAX_LINES) -> list[tuple[str, str, int, int]]:
    """(file relative to ``root``, qualified name, first line, length) of every function
    (methods and nested functions included) longer than ``limit`` lines."""
    found: list[tuple[str, str, int, int]] = []

    def visit(node: ast.AST, rel: str, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = prefix
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    n = (child.end_lineno or child.lineno) - child.lineno + 1
                    if n > limit:
                        found.append((rel, name, child.lineno, n))
                name += "."
            visit(child, rel, name)

    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        visit(ast.parse(path.read_text(encoding="utf-8"), rel), rel, "")
    return found


@functools.cache
def _src_long() -> list[tuple[str, str, int, int]]:
    return long_functions(SRC)


def test_no_function_is_over_120_lines() -> None:
    long = [
        f"{rel}:{line} {name} is {n} lines"
        for rel, name, line, n in _src_long()
        if not rel.startswith(GENERATED) and (rel, name) not in PENDING
    ]
    assert not long, "split into named stages: " + "; ".join(long)


def test_the_pending_entries_are_still_long() -> None:
    """An entry whose function was split (or moved) is removed from PENDING."""
    long = {(rel, name) for rel, name, _, _ in _src_long()}
    stale = sorted(PENDING - long)
    assert not stale, f"remove from PENDING, no longer over {MAX_LINES} lines: {stale}"


def test_the_walk_finds_long_methods_and_nested_functions(tmp_path: Path) -> None:
    def body(indent: str) -> list[str]:
        return [f"{indent}x{i} = {i}" for i in range(MAX_LINES)]

    lines = ["class C:", "    def m(self):", *body(" " * 8)]  # 121 lines
    lines += ["def f():", "    def g():", *body(" " * 8)]  # f 122, g 121
    lines += ["def short():", "    return 1"]
    (tmp_path / "m.py").write_text("\n".join(lines) + "\n")
    got = {(name, n) for _, name, _, n in long_functions(tmp_path)}
    assert got == {("C.m", MAX_LINES + 1), ("f", MAX_LINES + 2), ("f.g", MAX_LINES + 1)}
