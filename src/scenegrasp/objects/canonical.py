"""Bring meshes into the NOCS canonical frame and check that they are fit for labelling.

Canonical frame (REFERENCE section 2): the tight axis-aligned bounding box is centred at the
origin and its diagonal is 1; y is up. Orientation is per category and documented in
``scenegrasp.objects.procedural``; this module does not rotate.
"""

from __future__ import annotations

import numpy as np
import trimesh


class MeshError(ValueError):
    """A mesh that cannot be used: degenerate, not watertight after repair, or unreadable."""


def canonicalize(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Return a copy centred on its bounding-box centre and scaled to unit bbox diagonal."""
    lo, hi = mesh.bounds
    diag = float(np.linalg.norm(hi - lo))
    if not np.isfinite(diag) or diag <= 1e-12:
        raise MeshError(f"mesh is degenerate: bounding-box diagonal is {diag:g}")
    out = mesh.copy()
    out.apply_translation(-(lo + hi) / 2.0)
    out.apply_scale(1.0 / diag)
    return out


def repair_mesh(mesh: trimesh.Trimesh, name: str = "mesh") -> trimesh.Trimesh:
    """Repair what can be repaired (duplicate/degenerate faces, winding, small holes).

    Raises :class:`MeshError` naming ``name`` if the result is still not a watertight volume with
    positive volume, because the labeller's inside/outside tests need a closed surface.
    """
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(f"{name}: mesh has no faces or fewer than 4 vertices")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{name}: mesh has non-finite vertex coordinates")
    out = mesh.copy()
    out.merge_vertices()
    out.update_faces(out.nondegenerate_faces())
    out.update_faces(out.unique_faces())
    out.remove_unreferenced_vertices()
    if not out.is_watertight:
        trimesh.repair.fill_holes(out)
    trimesh.repair.fix_normals(out)
    if not out.is_watertight:
        raise MeshError(
            f"{name}: mesh is not watertight and could not be repaired "
            f"({len(out.faces)} faces, euler number {out.euler_number}); "
            "close its holes or remesh it (e.g. with manifold3d) before labelling"
        )
    if out.volume <= 0:
        raise MeshError(f"{name}: mesh encloses no positive volume (volume {out.volume:g})")
    return out


def check_canonical(mesh: trimesh.Trimesh, tol: float = 1e-6) -> None:
    """Raise :class:`MeshError` unless the mesh is centred with unit bbox diagonal (within tol)."""
    lo, hi = mesh.bounds
    diag = float(np.linalg.norm(hi - lo))
    centre = (lo + hi) / 2.0
    if abs(diag - 1.0) > tol or np.abs(centre).max() > tol:
        raise MeshError(
            f"mesh is not canonical: bbox diagonal {diag:.9f} (want 1), centre {centre} (want 0)"
        )
