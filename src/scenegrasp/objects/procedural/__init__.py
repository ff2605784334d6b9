"""Procedural meshes of the six NOCS categories plus distractors, in the NOCS canonical frame.

NOCS/ShapeNet meshes cannot be downloaded here, so every category is a parametric family drawn
from a seed: ``generate_object(category, seed)`` returns a watertight, outward-wound mesh with
its tight bounding box centred at the origin and a bounding-box diagonal of 1, deterministic in
``(category, seed)``. ``sample_parameters`` gives the drawn shape parameters (plain JSON values,
for a dataset manifest) and ``build_object`` rebuilds a mesh from them.

Orientation conventions (canonical frame, right-handed):

- y is up for every category, and every object rests on its base: the smallest y is the
  resting bottom (flat base, foot ring or base slab).
- bottle, bowl, can, mug: the symmetry axis of the body is y; bowls and mugs open towards +y.
- mug: the handle points towards +x and lies in the z = 0 plane (mirror symmetric in z).
- laptop: the base lies in the xz plane at the bottom, keyboard side up, width along x; the
  hinge runs along x at the back (-z side); the lid rises from the hinge (opening angle 60-130
  degrees between base and lid) and its screen faces +z, towards the user.
- camera: the lens points along +z; top details (shutter button, dial, viewfinder hump, flash)
  are on +y; the hand grip is on the -x side of the front (the photographer's right).
- distractor: no canonical orientation; built resting on its base with y up.

Category modules (one family each) expose ``sample(ParamSampler)`` and ``build(params)``;
shared construction lives in ``_shapes`` (lathe solids, swept tubes, rounded boxes, booleans).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import ModuleType

import trimesh

from ..canonical import MeshError, canonicalize
from ..categories import get_category
from . import bottle, bowl, camera, can, distractor, laptop, mug
from ._params import Params, ParamSampler, ParamValue, check_seed

__all__ = [
    "GENERATORS",
    "ObjectGenerator",
    "build_object",
    "generate_object",
    "sample_parameters",
]


@dataclass(frozen=True)
class ObjectGenerator:
    """One category's family: ``gen(seed)`` is ``generate_object(gen.category, seed)``.

    ``sample(seed)`` draws the parameters, ``build(params)`` makes the raw (not canonicalised)
    mesh in the category's orientation at construction scale.
    """

    category: str
    draw: Callable[[ParamSampler], None]  # draws the parameters into the sampler's record
    build: Callable[[Mapping[str, ParamValue]], trimesh.Trimesh]

    def sample(self, seed: int) -> Params:
        """Shape parameters drawn for ``seed`` (includes ``category`` and ``seed``)."""
        ps = ParamSampler(self.category, seed)
        self.draw(ps)
        return ps.params

    def __call__(self, seed: int) -> trimesh.Trimesh:
        return _finish(self.build(self.sample(seed)), f"{self.category} seed {seed}")


def _generator(name: str, module: ModuleType) -> ObjectGenerator:
    return ObjectGenerator(name, module.sample, module.build)


GENERATORS: dict[str, ObjectGenerator] = {
    name: _generator(name, module)
    for name, module in (
        ("bottle", bottle),
        ("bowl", bowl),
        ("camera", camera),
        ("can", can),
        ("laptop", laptop),
        ("mug", mug),
        ("distractor", distractor),
    )
}


def _resolve(category: str) -> ObjectGenerator:
    """The generator for a category name (or NOCS synset); ValueError lists the valid names."""
    if not isinstance(category, str):
        raise ValueError(f"category must be a string, got {category!r}")
    return GENERATORS[get_category(category).name]


def _finish(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """Merge duplicate vertices, check the solid, and bring it into the canonical frame."""
    mesh = mesh.copy()
    mesh.merge_vertices()
    mesh.remove_unreferenced_vertices()
    if not mesh.is_volume:
        raise MeshError(
            f"{name}: procedural mesh is not a closed, consistently wound positive volume "
            f"(watertight {mesh.is_watertight}, winding {mesh.is_winding_consistent})"
        )
    out = canonicalize(mesh)
    # the test repair_mesh applies: dropping these faces would open the mesh
    slivers = int((~out.nondegenerate_faces()).sum())
    if slivers:
        raise MeshError(f"{name}: procedural mesh has {slivers} degenerate (sliver) faces")
    return out


def sample_parameters(category: str, seed: int) -> dict[str, float | int | str]:
    """Shape parameters drawn for ``(category, seed)``: JSON-serialisable, for the manifest.

    Lengths are in the generator's construction units (relative to a body radius or width),
    not metres: the metric scale is chosen separately (``categories.sample_scales``).
    """
    return _resolve(category).sample(check_seed(seed))


def build_object(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Rebuild the canonical mesh from parameters returned by :func:`sample_parameters`."""
    if "category" not in params:
        raise ValueError("parameters need a 'category' entry (as sample_parameters returns)")
    gen = _resolve(str(params["category"]))
    return _finish(gen.build(params), f"{gen.category} {dict(params)}")


def generate_object(category: str, seed: int) -> trimesh.Trimesh:
    """Watertight mesh of one procedural instance in the NOCS canonical frame.

    Bounding box centred at the origin with unit diagonal, y up, per-category orientation as in
    this package's docstring, deterministic from ``(category, seed)``. ``category`` is one of
    bottle, bowl, camera, can, laptop, mug, distractor (or a NOCS synset id); an unknown name
    raises ValueError listing the valid ones. ``seed`` is a non-negative integer.
    Returns a mesh with vertices (V, 3) and faces (F, 3).
    """
    gen = _resolve(category)
    return gen(check_seed(seed))
