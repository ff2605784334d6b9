"""The package's layers (docs/architecture.md): imports flow one way, with a shrinking list of
known exceptions.

Every runtime import between ``scenegrasp`` packages is read from the source (``ast``; imports
under ``if TYPE_CHECKING:`` do not count). An import from a higher layer into a lower one fails
the test unless it is in ``KNOWN_AGAINST_THE_FLOW``, and an entry there that no longer occurs
fails it too, so the list only shrinks.
"""

from __future__ import annotations

import ast
from pathlib import Path

import scenegrasp

PACKAGE = Path(scenegrasp.__file__).parent

#: Low to high; a package may import its own layer and those before it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("scenegrasp", "config", "config_types"),
    ("utils",),
    ("gripper",),
    ("geometry",),
    ("objects",),
    ("predictions",),
    ("grasps",),
    ("nocs",),
    ("scenes",),
    ("data",),
    ("losses",),
    ("metrics",),
    ("models",),
    ("vis",),
    ("inference",),
    ("evaluation",),
    ("training",),
    ("pipeline", "cli", "__main__"),
)

#: (importing module, imported module): today's imports against the flow (issue 18 removes them).
KNOWN_AGAINST_THE_FLOW: frozenset[tuple[str, str]] = frozenset({
    ("evaluation.run", "training.retest"),
    ("evaluation.run", "training.tracking"),
    ("losses.scene", "models.scene_net.decode"),
    ("losses.scene", "models.scene_net.pose_anchor"),
    ("losses.scene", "models.scene_net.rotation"),
    ("losses.yaw_bins", "models.scene_net.yaw_bins"),
    ("metrics.scene_diagnostics", "models.scene_net.decode"),
    ("metrics.scene_diagnostics", "models.scene_net.pose_anchor"),
    ("objects.dataset_gen", "grasps.labeller"),
    ("objects.dataset_gen", "grasps.labels"),
    ("objects.dataset_gen", "vis.object_grid"),
    ("objects.object_set", "grasps.labels"),
    ("objects.repair_bench", "grasps.labeller"),
    ("training.retest", "cli"),
})  # fmt: skip

#: Module import cycles allowed (sorted tuples of module names): none.
KNOWN_CYCLES: frozenset[tuple[str, ...]] = frozenset()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts) or "scenegrasp"


def _runtime_imports(path: Path) -> set[str]:
    """The ``scenegrasp`` modules a file imports at run time, without the package prefix."""
    tree = ast.parse(path.read_text())
    type_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            type_only.update(id(n) for n in ast.walk(node))
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        names = []
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            if name == "scenegrasp":
                found.add("scenegrasp")
            elif name.startswith("scenegrasp."):
                found.add(name.removeprefix("scenegrasp."))
    return found


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _runtime_imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def _rank(module: str) -> int:
    top = module.split(".")[0]
    for rank, layer in enumerate(LAYERS):
        if top in layer:
            return rank
    raise AssertionError(f"package {top!r} ({module}) is in no layer: add it to LAYERS")


def _cycles(graph: dict[str, set[str]]) -> set[tuple[str, ...]]:
    """Strongly connected components of more than one module (Tarjan, iterative enough here)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: set[tuple[str, ...]] = set()

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.add(tuple(sorted(component)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_every_package_has_a_layer():
    for module in _graph():
        _rank(module)


def test_imports_flow_from_high_layers_to_low_ones():
    against = {(a, b) for a, imports in _graph().items() for b in imports if _rank(b) > _rank(a)}
    new = sorted(against - KNOWN_AGAINST_THE_FLOW)
    gone = sorted(KNOWN_AGAINST_THE_FLOW - against)
    assert not new, f"imports against the layers (docs/architecture.md): {new}"
    assert not gone, f"fixed, so remove them from KNOWN_AGAINST_THE_FLOW: {gone}"


def test_no_new_import_cycles():
    cycles = _cycles(_graph())
    assert cycles <= KNOWN_CYCLES, f"new import cycles: {sorted(cycles - KNOWN_CYCLES)}"
    assert KNOWN_CYCLES <= cycles, f"fixed, so remove from KNOWN_CYCLES: {KNOWN_CYCLES - cycles}"


def test_the_checker_sees_an_import_against_the_flow(tmp_path):
    source = tmp_path / "m.py"
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "import scenegrasp.models.decoders\n"
        "if TYPE_CHECKING:\n    from scenegrasp.evaluation import pose\n"
        "def f():\n    from scenegrasp.inference import predictor\n"
    )
    assert _runtime_imports(source) == {"models.decoders", "inference"}
    assert _rank("inference.predictor") > _rank("models.decoders") > _rank("objects")
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == {("a", "b", "c")}
