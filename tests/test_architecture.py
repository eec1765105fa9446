"""The import graph of the project follows its layers: pedmujoco <- data <- training <- fitting,
and inside each layer its rooms (sub-packages) in their order (docs/architecture.md).

Why a test: an upward import (the simulator reaching into training to load a run) makes the
core impossible to use, test or reason about without everything above it, and such arrows
creep back in silently. The graph is read from the source with ``ast`` (module-level and
function-level imports alike), so nothing is imported to check it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("pedmujoco", "data", "training", "fitting")
"""Lowest first: a module may import its own package or any package to its left."""
MAX_LINES = 300  # issue 29: a module over it does more than one job
TOP = ""
"""The room of a layer's top-level modules: its commands and the old paths users have."""
ROOMS: dict[str, tuple[str, ...]] = {
    "pedmujoco": ("tools", "world", "humans", "task", "sim", "views", "envs", TOP),
    "data": ("canonical", "extraction", "readers", "derived", TOP),
    "training": ("settings", "runfolder", "bc", "loader", "sac", TOP),
    "fitting": ("measures", "evaluation", "optimise", "experiments", "study", TOP),
}
"""Each layer's rooms, lowest first: a module may import its own room, a room to its left in
its layer, or any room of a layer to the left. ``loader`` is ``training/loader.py``, a room of
one module (both the SAC loop and every layer above load runs through it)."""


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def project_files() -> dict[str, Path]:
    """Module name -> source file, for every module of the four packages."""
    return {_module_name(p): p for pkg in LAYERS for p in sorted((ROOT / pkg).rglob("*.py"))}


def _resolve(name: str, modules: set[str]) -> str | None:
    """The project module an imported dotted name refers to (longest known prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in modules:
            return cand
    return None


def imports_of(module: str, path: Path, modules: set[str]) -> set[str]:
    """Project modules imported anywhere in ``path`` (module level or inside functions)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            # "from pkg import mod" names a submodule; "from mod import name" names mod.
            names = [f"{base}.{a.name}" for a in node.names] + [base]
        for n in names:
            target = _resolve(n, modules)
            if target is not None and target != module:
                out.add(target)
    return out


def import_graph() -> dict[str, set[str]]:
    files = project_files()
    mods = set(files)
    graph = {m: imports_of(m, p, mods) for m, p in files.items()}
    # A package's __init__ importing its own submodules is not an edge between modules
    # (importing pkg.sub always runs pkg/__init__ first); other edges of __init__ count.
    for m in list(graph):
        if m in LAYERS:
            graph[m] = {t for t in graph[m] if not t.startswith(m + ".")}
    return graph


def _layer(module: str) -> int:
    return LAYERS.index(module.split(".")[0])


def _room(module: str) -> int:
    """Index of the module's room in its layer's ``ROOMS`` (the top-level modules are last)."""
    layer, *rest = module.split(".")
    rooms = ROOMS[layer]
    return rooms.index(rest[0]) if rest and rest[0] in rooms else rooms.index(TOP)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first = last), or None."""
    colour: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        colour[n] = 1
        stack.append(n)
        for t in sorted(graph.get(n, ())):
            if colour.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if colour.get(t) is None:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        colour[n] = 2
        return None

    for n in sorted(graph):
        if colour.get(n) is None:
            found = visit(n)
            if found:
                return found
    return None


def test_the_graph_sees_function_level_and_relative_imports(tmp_path: Path) -> None:
    """The walker must see what the layer test relies on, or the test below proves nothing."""
    src = tmp_path / "m.py"
    # fictional module names, so that a rewrite of the project's paths leaves them alone
    src.write_text("def f():\n    from upper.loader import load_run\n    import top.bo\n"
                   "from . import geometry\n")
    mods = {"low.m", "low.geometry", "upper.loader", "top.bo"}
    assert imports_of("low.m", src, mods) == {"low.geometry", "upper.loader", "top.bo"}
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_graph_covers_the_packages() -> None:
    g = import_graph()
    assert {"pedmujoco.sim.batch", "data.canonical.load", "training.sac.run", "fitting.fit"} <= set(g)
    # the command parses and calls its library (training.sac.launch), which reaches the layer below
    assert "training.sac.launch" in g["training.sac.run"]
    assert any(t.startswith("pedmujoco.") for t in g["training.sac.launch"])


def test_no_import_points_down_the_layers() -> None:
    g = import_graph()
    bad = sorted(f"{m} -> {t}" for m, ts in g.items() for t in ts if _layer(t) > _layer(m))
    assert not bad, "imports against the layers pedmujoco <- data <- training <- fitting:\n" + "\n".join(bad)


def test_every_room_is_listed() -> None:
    """A new sub-package must be given its floor, or the room test below would not see it."""
    rooms = {(m.split(".")[0], m.split(".")[1]) for m, p in project_files().items()
             if m.count(".") == 1 and p.name == "__init__.py"}
    missing = sorted(f"{lay}.{r}" for lay, r in rooms if r not in ROOMS[lay])
    assert not missing, f"sub-packages without a place in ROOMS: {missing}"


def test_no_import_points_up_the_rooms_of_a_layer() -> None:
    g = import_graph()
    bad = sorted(f"{m} -> {t}" for m, ts in g.items() for t in ts
                 if _layer(t) == _layer(m) and _room(t) > _room(m))
    assert not bad, "imports against the rooms of a layer (docs/architecture.md):\n" + "\n".join(bad)


def test_sub_package_inits_hold_only_their_docstring() -> None:
    """A sub-package's __init__ re-exporting its modules would add arrows the room test misses."""
    bad = [m for m, p in project_files().items() if p.name == "__init__.py" and m not in LAYERS
           and any(not isinstance(n, ast.Expr) for n in ast.parse(p.read_text()).body)]
    assert not bad, f"sub-package __init__ with code: {bad}"


def test_no_import_cycle_between_modules() -> None:
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_no_import_cycle_between_packages() -> None:
    g = import_graph()
    pg: dict[str, set[str]] = {p: set() for p in LAYERS}
    for m, ts in g.items():
        for t in ts:
            if t.split(".")[0] != m.split(".")[0]:
                pg[m.split(".")[0]].add(t.split(".")[0])
    cycle = find_cycle(pg)
    assert cycle is None, "package cycle: " + " -> ".join(cycle or [])


@pytest.mark.parametrize("module", sorted(project_files()))
def test_no_module_over_the_line_cap(module: str) -> None:
    n = len(project_files()[module].read_text().splitlines())
    assert n <= MAX_LINES, f"{module}: {n} lines > {MAX_LINES}; split it by job"


def test_every_module_has_its_line_in_docs_architecture() -> None:
    """docs/architecture.md names every module with its job, so it stays true as files move."""
    doc = (ROOT / "docs" / "architecture.md").read_text()
    missing = [m for m, p in project_files().items() if p.name != "__init__.py"
               and f"`{m.split('.', 1)[1].replace('.', '/')}.py`" not in doc]
    assert not missing, f"modules without a line in docs/architecture.md: {missing}"
