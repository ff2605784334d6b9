"""Meshes broken the ways real meshes are: the known-answer cases of `scenegrasp bench repair`.

Each breakage (:data:`BREAKAGES`) makes an open, multi-part or inconsistent copy of a canonical
mesh (unit bbox diagonal, y up):

* ``holes``: three round patches of faces removed (radius 3 % of the diagonal);
* ``open_top``: the faces of the top 1 % of the height removed (a mug's rim, a bottle's cap);
* ``parts``: cut at a random height into an upper part (its cut closed by trimesh's hole fill
  where it can) and a lower part left open at the cut and reaching 2 % of the diagonal into the
  upper one (overlapping parts, an open end);
* ``sheet``: the faces that look towards the vertical axis removed, so a mug's or bowl's wall
  is a single zero-thickness sheet (its outer skin);
* ``soup``: 20 % of the faces flipped, 10 % duplicated, 50 unreferenced vertices.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

__all__ = ["BREAKAGES", "break_mesh"]


def _remove(mesh: trimesh.Trimesh, drop: np.ndarray) -> trimesh.Trimesh:
    out = trimesh.Trimesh(mesh.vertices, mesh.faces[~drop], process=False)
    out.remove_unreferenced_vertices()
    return out


def _holes(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    centres = mesh.triangles_center
    seeds = centres[rng.choice(len(centres), 3, replace=False)]
    drop = (np.linalg.norm(centres[:, None] - seeds[None], axis=-1) < 0.03).any(axis=1)
    return _remove(mesh, drop)


def _open_top(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    lo, hi = mesh.bounds
    return _remove(mesh, mesh.triangles_center[:, 1] > hi[1] - 0.01 * (hi[1] - lo[1]) - 1e-9)


def _parts(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    lo, hi = mesh.bounds
    cut = lo[1] + rng.uniform(0.35, 0.65) * (hi[1] - lo[1])
    height = mesh.triangles_center[:, 1]
    upper = _remove(mesh, height < cut)
    trimesh.repair.fill_holes(upper)  # its cut closed by fans where trimesh can
    lower = _remove(mesh, height > cut + 0.02)
    both = trimesh.util.concatenate([upper, lower])
    assert isinstance(both, trimesh.Trimesh)
    return both


def _sheet(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    centre = mesh.bounds.mean(axis=0)
    radial = mesh.triangles_center - centre
    radial[:, 1] = 0.0
    return _remove(mesh, np.einsum("nd,nd->n", mesh.face_normals, radial) < -1e-9)


def _soup(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    faces = mesh.faces.copy()
    flip = rng.random(len(faces)) < 0.2
    faces[flip] = faces[flip][:, ::-1]
    doubled = np.concatenate([faces, faces[rng.random(len(faces)) < 0.1]])
    extra = rng.uniform(-0.5, 0.5, (50, 3))
    return trimesh.Trimesh(np.concatenate([mesh.vertices, extra]), doubled, process=False)


#: name -> ``(canonical mesh, rng) -> broken copy``
BREAKAGES: dict[str, Callable[[trimesh.Trimesh, np.random.Generator], trimesh.Trimesh]] = {
    "holes": _holes,
    "open_top": _open_top,
    "parts": _parts,
    "sheet": _sheet,
    "soup": _soup,
}


def break_mesh(mesh: trimesh.Trimesh, breakage: str, seed: int = 0) -> trimesh.Trimesh:
    """A copy of the watertight canonical ``mesh`` broken by ``breakage`` (see the module docstring)."""
    if breakage not in BREAKAGES:
        raise ValueError(f"breakage must be one of {sorted(BREAKAGES)}, got {breakage!r}")
    return BREAKAGES[breakage](mesh, np.random.default_rng(seed))
