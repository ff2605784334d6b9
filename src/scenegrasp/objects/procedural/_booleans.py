"""Boolean union and difference of meshes with manifold3d, robust to coplanar faces."""

from __future__ import annotations

from collections.abc import Sequence

import manifold3d
import numpy as np
import trimesh

_NUDGE = np.array([0.31, 0.17, 0.23])  # fixed and generic, so that retries are deterministic

_NUDGES = (0.0, 1e-5, 2e-5, 4e-5)  # offsets of the later parts, relative to the size

# the height below which a face counts as degenerate here, relative to the size: trimesh (and
# so repair_mesh) drops faces lower than 1e-8 at unit size
_DEGENERATE_HEIGHT = 1.5e-8


def _to_manifold(mesh: trimesh.Trimesh, offset: np.ndarray) -> manifold3d.Manifold:
    out = manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(mesh.vertices + offset, dtype=np.float64),
            tri_verts=np.ascontiguousarray(mesh.faces, dtype=np.uint64),
        )
    )
    if out.status() != manifold3d.Error.NoError:
        raise RuntimeError(f"boolean input is not an oriented 2-manifold: {out.status()}")
    return out


def _at_working_precision(result: manifold3d.Manifold, size: float) -> manifold3d.Manifold:
    """``result`` with manifold3d's precision set to the degenerate-face height used here.

    manifold3d 4 removes degenerate triangles at its own precision (about 1e-12 of the size in
    float64, where 3.x's ``simplify`` collapsed them at its tolerance), so near-collinear
    triangles along an intersection curve (three curve vertices on one line, on both
    surfaces) survive it and ``simplify``, and fail the height test below. Declaring the
    precision the rest of the pipeline works at lets its degenerate removal collapse them.
    manifold3d 3.x has no ``with_precision`` and needs nothing.
    """
    with_precision = getattr(result, "with_precision", None)
    if with_precision is None:
        return result
    return with_precision(_DEGENERATE_HEIGHT * size)


def _boolean(op: manifold3d.OpType, meshes: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """A manifold3d boolean in float64, free of slivers, checked to be a closed volume.

    manifold3d is called directly rather than through ``trimesh.boolean``, which passes float32
    vertices. Where a part's surface runs (nearly) through another part's vertex or edge, the
    result has sliver triangles or distinct vertices at one position, which vertex merging or
    degenerate-face removal (as ``canonical.repair_mesh`` does) turn into a non-manifold mesh.
    ``simplify`` (tolerance 1e-6 of the size) removes most slivers; if some remain, the parts
    after the first are moved by a tiny fixed offset (at most 4e-5 of the size, invisible)
    and the boolean is retried, which breaks such coincidences.
    """
    size = float(np.linalg.norm(meshes[0].extents))
    if op == manifold3d.OpType.Add:
        size = max(size, *(float(np.linalg.norm(m.extents)) for m in meshes))
    first = _to_manifold(meshes[0], np.zeros(3))
    for nudge in _NUDGES:
        offset = nudge * size * _NUDGE
        parts = [first, *(_to_manifold(m, offset) for m in meshes[1:])]
        result = _at_working_precision(manifold3d.Manifold.batch_boolean(parts, op), size)
        raw = result.simplify(1e-6 * size).to_mesh64()
        vertices = np.asarray(raw.vert_properties)[:, :3]
        out = trimesh.Trimesh(vertices=vertices, faces=np.asarray(raw.tri_verts), process=False)
        out.merge_vertices()
        # the caller checks the finished, canonical mesh exactly; this is the same test here
        degenerate = ~out.nondegenerate_faces(height=_DEGENERATE_HEIGHT * size)
        if not degenerate.any() and out.is_volume:
            return out
    raise RuntimeError(
        f"boolean {op.name} gave {int(degenerate.sum())} sliver faces or a mesh that is not "
        "a closed positive volume, after nudged retries (avoid coplanar or coincident parts)"
    )


def union(meshes: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean union through manifold3d (watertight in, watertight out)."""
    if not meshes:
        raise ValueError("union needs at least one mesh")
    if len(meshes) == 1:
        return meshes[0]
    return _boolean(manifold3d.OpType.Add, meshes)


def difference(mesh: trimesh.Trimesh, cutters: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """``mesh`` minus every cutter, through manifold3d."""
    if not cutters:
        return mesh
    return _boolean(manifold3d.OpType.Subtract, [mesh, *cutters])
