"""The package's import graph: layers point one way and no module imports itself back.

Every ``import``/``from ... import`` of a think3d module counts, the lazy ones inside functions
included (a lazy import that climbs a layer is still a dependency that climbs).
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import think3d

SOURCE = Path(think3d.__file__).parent

# Lowest first. A module may import its own layer and the layers below it, never above.
LAYERS: list[set[str]] = [
    {"errors", "limits", "_tags", "_redact", "_keys", "_deprecation"},
    {"_checks", "_io", "_json", "threads"},
    {"scene", "scene_io", "images", "extractors", "_kernels"},
    {"answers", "geometry", "models", "_aot"},
    {"render", "_raster", "draw", "synthetic", "recon", "spatial", "sandbox"},
    {"agent"},
    {"bench"},
    {"rl", "serve", "viz"},
    {"cli", "__main__", ""},  # "" is the package face, think3d/__init__.py
]
LAYER = {area: level for level, areas in enumerate(LAYERS) for area in areas}


def module_name(path: Path) -> str:
    parts = ["think3d", *path.relative_to(SOURCE).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports() -> dict[str, set[str]]:
    """Module → the think3d modules it imports (``from think3d import x`` names module x)."""
    modules = {module_name(p): p for p in SOURCE.rglob("*.py")}
    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # ``from think3d import _kernels`` imports a module; ``from think3d.x import f``
                # imports from one.
                names = [f"{node.module}.{a.name}" for a in node.names]
                targets = [n for n in names if n in modules] or [node.module]
            for target in targets:
                if target in modules and target != name:
                    graph[name].add(target)
    return graph


def area(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_area_has_a_layer():
    areas = {area(m) for m in imports()} | {area(t) for ts in imports().values() for t in ts}
    assert areas <= set(LAYER), f"add {sorted(areas - set(LAYER))} to LAYERS"


def test_no_import_climbs_a_layer():
    climbs = sorted(
        f"{module} -> {target}"
        for module, targets in imports().items()
        for target in targets
        if LAYER[area(target)] > LAYER[area(module)]
    )
    assert climbs == []


def test_no_import_cycles():
    graph = imports()
    # A package's __init__ re-exports its submodules; a submodule importing the package
    # itself would close a loop, which the search below finds like any other.
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(module: str, trail: list[str]) -> None:
        state[module] = 1
        for target in sorted(graph.get(module, ())):
            if state.get(target) == 1:
                cycles.append([*trail[trail.index(target) :], target])
            elif target not in state:
                visit(target, [*trail, target])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == []


def test_the_viewer_only_draws():
    """Reading inputs (bench, recon) lives in viz.inputs; the viewer imports neither."""
    imported = imports()["think3d.viz.viewer"]
    assert not {m for m in imported if area(m) in ("bench", "recon")}, imported
