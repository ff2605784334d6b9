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
    ("encoding",),
    ("data",),
    ("losses",),
    ("metrics",),
    ("models",),
    ("vis",),
    ("inference",),
    ("evaluation",),
    ("training",),
    ("tasks", "pipeline", "cli", "__main__"),
)

#: (importing module, imported module): today's imports against the flow (issue 18 removes them).
KNOWN_AGAINST_THE_FLOW: frozenset[tuple[str, str]] = frozenset()

#: Module import cycles allowed (sorted tuples of module names): none.
KNOWN_CYCLES: frozenset[tuple[str, ...]] = frozenset()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts) or "scenegrasp"


def _is_module(name: str) -> bool:
    """``name`` (without the ``scenegrasp.`` prefix) is a module or package of the source."""
    base = PACKAGE.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _type_only(tree: ast.AST) -> set[int]:
    """ids of the nodes in the body of an ``if TYPE_CHECKING:`` (not its ``else``)."""
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            for statement in node.body:
                skipped.update(id(n) for n in ast.walk(statement))
    return skipped


def _runtime_imports(path: Path, module: str | None = None) -> set[str]:
    """The ``scenegrasp`` modules a file imports at run time, without the package prefix.

    ``module`` is the file's own dotted name (for relative imports). ``from a import b`` counts
    as importing ``a.b`` when ``b`` is a module, else ``a``."""
    module = _module_name(path) if module is None else module
    tree = ast.parse(path.read_text())
    type_only = _type_only(tree)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "scenegrasp" or alias.name.startswith("scenegrasp."):
                    found.add(alias.name.removeprefix("scenegrasp").lstrip(".") or "scenegrasp")
            continue
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            parent = package[: len(package) - (node.level - 1)] if node.level > 1 else package
            base = ".".join([*parent, *([node.module] if node.module else [])])
        elif node.module == "scenegrasp" or (node.module or "").startswith("scenegrasp."):
            base = node.module.removeprefix("scenegrasp").lstrip(".")  # type: ignore[union-attr]
        else:
            continue
        for alias in node.names:
            sub = f"{base}.{alias.name}" if base else alias.name
            if alias.name != "*" and _is_module(sub):
                found.add(sub)
            else:
                found.add(base or "scenegrasp")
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


def _shim_edges() -> set[tuple[str, str]]:
    """(old, new) of every moved module: its shim at the old path may import the new home."""
    prefix = "scenegrasp."
    return {(old.removeprefix(prefix), new.removeprefix(prefix)) for old, new in MOVED.items()}


def test_imports_flow_from_high_layers_to_low_ones():
    graph = _graph()
    against = {(a, b) for a, imports in graph.items() for b in imports if _rank(b) > _rank(a)}
    against -= _shim_edges()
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
        "else:\n    from scenegrasp import pipeline\n"
        "def f():\n    from scenegrasp.inference import predictor, InferenceObject\n"
        "from . import sdf\nfrom ..utils.io import atomic_path\n"
    )
    found = _runtime_imports(source, module="geometry.m")
    assert found == {"models.decoders", "pipeline", "inference.predictor", "inference",
                     "geometry.sdf", "utils.io"}  # fmt: skip
    assert _rank("inference.predictor") > _rank("models.decoders") > _rank("objects")
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == {("a", "b", "c")}


#: Old module -> where it moved; the old path must keep every name of the new one.
MOVED = {
    "scenegrasp.scenes.generate": "scenegrasp.tasks.generate_scenes",
    "scenegrasp.pipeline": "scenegrasp.tasks.pipeline",
    "scenegrasp.grasps.tasks": "scenegrasp.tasks.labels",
    "scenegrasp.models.bench_decoder": "scenegrasp.tasks.bench_decoder",
    "scenegrasp.scenes.bench": "scenegrasp.tasks.bench_scenes",
    "scenegrasp.evaluation.bench": "scenegrasp.tasks.bench_eval",
    "scenegrasp.inference.bench_predict": "scenegrasp.tasks.bench_predict",
    "scenegrasp.inference.export_task": "scenegrasp.tasks.export",
    "scenegrasp.inference.predict_task": "scenegrasp.tasks.predict",
    "scenegrasp.objects.dataset_gen": "scenegrasp.tasks.generate_objects",
    "scenegrasp.objects.repair_bench": "scenegrasp.tasks.bench_repair",
    "scenegrasp.training.retest": "scenegrasp.tasks.retest",
    "scenegrasp.models.scene_net.nocs_fit": "scenegrasp.encoding.nocs_fit",
    "scenegrasp.models.scene_net.pose_anchor": "scenegrasp.encoding.pose_anchor",
    "scenegrasp.models.scene_net.rotation": "scenegrasp.encoding.rotation",
    "scenegrasp.models.scene_net.yaw_bins": "scenegrasp.encoding.yaw_bins",
    "scenegrasp.grasps.labels": "scenegrasp.objects.grasp_labels",
    "scenegrasp.evaluation.pose": "scenegrasp.metrics.pose_map",
    "scenegrasp.evaluation.pose_metric": "scenegrasp.metrics.pose_metric",
    "scenegrasp.evaluation.predictions": "scenegrasp.predictions",
    "scenegrasp.vis.camera": "scenegrasp.geometry.camera",
}


def test_moved_modules_still_export_every_name():
    import importlib

    for old_name, new_name in MOVED.items():
        old, new = importlib.import_module(old_name), importlib.import_module(new_name)
        names = [n for n in vars(new) if not n.startswith("__")]
        missing = [n for n in names if getattr(old, n, None) is not getattr(new, n)]
        assert not missing, f"{old_name} lost {missing} of {new_name}"
        assert set(old.__all__) == set(new.__all__)


#: Module size limit of docs/architecture.md, in lines.
MAX_MODULE_LINES = 500

#: Modules allowed over the limit, with their size, each only to shrink: none.
KNOWN_OVERSIZED: dict[str, int] = {}


def _module_lines() -> dict[str, int]:
    return {
        p.relative_to(PACKAGE).as_posix(): len(p.read_text().splitlines())
        for p in sorted(PACKAGE.rglob("*.py"))
    }


def test_modules_stay_under_the_size_limit():
    lines = _module_lines()
    new = {m: n for m, n in lines.items() if n > MAX_MODULE_LINES and m not in KNOWN_OVERSIZED}
    grown = {m: (KNOWN_OVERSIZED[m], n) for m, n in lines.items() if n > KNOWN_OVERSIZED.get(m, n)}
    fixed = sorted(m for m in KNOWN_OVERSIZED if lines.get(m, 0) <= MAX_MODULE_LINES)
    assert not new, f"modules over {MAX_MODULE_LINES} lines: {new}; split them"
    assert not grown, f"oversized modules grew (listed size, now): {grown}; split them"
    assert not fixed, f"now under the limit (or gone), so remove from KNOWN_OVERSIZED: {fixed}"
