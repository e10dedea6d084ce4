"""The house rule of ``wiggle/``: imports run one way, down the pipeline, and form no circle.

Every import in the library's sources (at module level and inside functions, ``from`` and
plain) is read with :mod:`ast`, resolved to the wiggle module it names, and mapped to its
room: a subpackage (``method``, ``files``, …) or a top-level module (``compute``, ``params``,
…). A room may import only rooms of a lower rank than its own (or itself); the module graph
must be acyclic. The ranks are the layout docs/layout.md draws.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest
from conftest import REPO

LIBRARY = REPO / "wiggle"

#: Each room's rank: a room may import rooms of lower rank only (and itself). Equal ranks are
#: siblings that must not know each other.
RANKS = {
    # the shared ground
    "wiggle": 0,  # the package root: __version__ only
    "errors": 0,
    "limits": 0,
    "params": 1,
    # the pipeline, bottom up
    "method": 2,
    "files": 3,
    "refine": 4,
    "compute": 5,
    "study": 6,
    "export": 6,
    "devices": 6,
    "robot": 6,
    "authoring": 7,
    "inspect": 8,
    "plots": 8,
    "viewer": 8,
    # the workflows on top
    "recorder": 9,
    "batch": 9,
    "simulation": 9,
}

#: What the library never imports: the CLI and the terminal's packages are the CLI's.
FORBIDDEN = ("wiggle_cli", "typer", "rich", "click")


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def library_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(LIBRARY.rglob("*.py"))}


def room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "wiggle"


def imports_of(path: Path, modules: dict[str, Path]) -> list[tuple[int, str]]:
    """(line, imported module) for every import in ``path``, a module of the library."""
    this = module_name(path)
    package = this if path.name == "__init__.py" else this.rpartition(".")[0]
    return imports_in(path.read_text(), package, modules)


def imports_in(source: str, package: str, modules: dict[str, Path]) -> list[tuple[int, str]]:
    """(line, imported module) for every import in ``source``, a module of ``package``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                anchor = parts[: len(parts) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                # `from wiggle.files import session` imports the module wiggle.files.session
                name = f"{base}.{alias.name}"
                found.append((node.lineno, name if name in modules else base))
    return found


def wiggle_targets(found: list[tuple[int, str]], modules: dict[str, Path]) -> list[tuple[int, str]]:
    """The imports of wiggle's modules among ``found``, each as the module it names."""
    targets = []
    for line, target in found:
        if target == "wiggle" or target.startswith("wiggle."):
            while target not in modules:  # `import wiggle.files.session.X`: the module
                target = target.rpartition(".")[0]
            targets.append((line, target))
    return targets


def wiggle_edges() -> list[tuple[str, int, str]]:
    modules = library_modules()
    return [
        (name, line, target)
        for name, path in modules.items()
        for line, target in wiggle_targets(imports_of(path, modules), modules)
    ]


def wrong_arrows(edges: list[tuple[str, int, str]]) -> list[str]:
    return [
        f"{src} (line {line}) imports {dst}: {room(src)} (rank {RANKS[room(src)]}) -> "
        f"{room(dst)} (rank {RANKS[room(dst)]})"
        for src, line, dst in edges
        if room(src) != room(dst) and RANKS[room(dst)] >= RANKS[room(src)]
    ]


def test_every_room_has_a_rank():
    rooms = {room(m) for m in library_modules()}
    assert rooms - {"profiles"} == set(RANKS), "a new room needs a rank here and in docs/layout.md"


def test_imports_run_down_the_pipeline():
    wrong = wrong_arrows(wiggle_edges())
    assert not wrong, "\n".join(wrong)


def test_no_import_circles():
    graph = defaultdict(set)
    for src, _, dst in wiggle_edges():
        if src != dst:
            graph[src].add(dst)
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(library_modules()):
        if node not in state and (cycle := visit(node)):
            pytest.fail("import circle: " + " -> ".join(cycle))


def test_library_never_imports_the_cli_or_the_terminal():
    modules = library_modules()
    wrong = [
        f"{name} (line {line}) imports {target}"
        for name, path in modules.items()
        for line, target in imports_of(path, modules)
        if target.split(".")[0] in FORBIDDEN
    ]
    assert not wrong, "\n".join(wrong)


def test_the_check_sees_arrows_up_and_sideways():
    """The checker itself, on a made-up module of ``method``: an arrow up (to ``files``, by a
    relative import inside a function), one sideways (``export`` from ``study``) and a fine one."""
    modules = library_modules()
    source = "from wiggle.errors import InputError\ndef f():\n    from ..files import session\n"
    found = wiggle_targets(imports_in(source, "wiggle.method", modules), modules)
    assert found == [(1, "wiggle.errors"), (3, "wiggle.files.session")]
    wrong = wrong_arrows([("wiggle.method.probe", line, dst) for line, dst in found])
    assert len(wrong) == 1 and "imports wiggle.files.session" in wrong[0]
    sideways = [("wiggle.study.probe", 1, "wiggle.export.checks")]
    assert wrong_arrows(sideways) and not wrong_arrows(
        [("wiggle.export.probe", 1, "wiggle.files.session")]
    )
