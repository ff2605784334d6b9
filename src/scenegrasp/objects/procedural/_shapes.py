"""Watertight building blocks for the procedural generators.

Lathe solids (:func:`loft`: a 2D (r, y) profile swept around the y axis, with a circular or
superellipse cross-section), swept tubes, rounded boxes and cylinders, 2D profile helpers (arcs,
fillets, offsets, loop removal) and boolean union/difference through manifold3d (called
directly, in float64). Every solid returned here is closed, consistently wound and has positive
volume; units are whatever the caller uses.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from scenegrasp.objects.procedural._booleans import difference, union
from scenegrasp.objects.procedural._profiles import (
    _AXIS_EPS,
    arc,
    check_profile,
    fillet_polyline,
    offset_polyline,
    polyline_length,
    resample,
    untangle,
)

# The profile and boolean helpers are re-exported: the families import every block from here.
__all__ = [
    "arc",
    "check_profile",
    "difference",
    "fillet_polyline",
    "hull",
    "loft",
    "offset_polyline",
    "place",
    "polyline_length",
    "resample",
    "rounded_box",
    "rounded_cylinder",
    "rounded_cylinder_profile",
    "rounded_slab",
    "superellipse",
    "sweep_tube",
    "union",
    "untangle",
]


def _finish(vertices: np.ndarray, faces: np.ndarray, what: str) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    if not mesh.is_volume:
        raise RuntimeError(f"{what}: construction produced an open, inconsistent or empty mesh")
    return mesh


def superellipse(sections: int, exponent: float = 2.0, phase: float = 0.0) -> np.ndarray:
    """Unit superellipse |x|^e + |z|^e = 1 sampled at ``sections`` angles, shape (sections, 2).

    ``exponent`` 2 is a circle; larger values approach a square with rounded corners. Angles
    start at +x (plus ``phase``, radians), so with ``phase`` 0 and ``sections`` divisible by 4
    the extents in x and z are exactly equal.
    """
    if exponent <= 0:
        raise ValueError(f"superellipse exponent must be positive, got {exponent}")
    t = 2 * np.pi * np.arange(sections) / sections + phase
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / exponent
    return np.column_stack([np.sign(c) * np.abs(c) ** e, np.sign(s) * np.abs(s) ** e])


def loft(
    profile: np.ndarray,
    sections: int = 64,
    exponents: float | np.ndarray = 2.0,
    closed: bool = False,
    phase: float = 0.0,
) -> trimesh.Trimesh:
    """Sweep an (r, y) profile (N, 2) around the y axis into a watertight solid.

    Each profile point becomes a ring of ``sections`` vertices on a superellipse of "radius" r
    (``exponents``: scalar or (N,), 2 = circle), points with r = 0 become single pole vertices.
    An open profile must start and end on the axis (a solid or a hollow vessel, topologically a
    sphere); ``closed=True`` joins the last point to the first (a ring, topologically a torus).
    ``phase`` turns the ring vertices about y: coaxial parts that are unioned later should not
    share vertex angles, or the boolean makes near-duplicate vertices that merging then fuses.
    """
    p = np.asarray(profile, dtype=float)
    check_profile(p, closed)
    if sections < 3:
        raise ValueError(f"loft needs at least 3 sections, got {sections}")
    n = len(p)
    exps = np.broadcast_to(np.asarray(exponents, dtype=float), (n,))
    verts: list[np.ndarray] = []
    rings: list[np.ndarray] = []  # vertex indices per profile point: (1,) pole or (sections,)
    count = 0
    for (r, y), e in zip(p, exps, strict=True):
        if r <= _AXIS_EPS:
            verts.append(np.array([[0.0, y, 0.0]]))
            rings.append(np.array([count]))
            count += 1
        else:
            xz = r * superellipse(sections, e, phase)
            verts.append(np.column_stack([xz[:, 0], np.full(sections, y), xz[:, 1]]))
            rings.append(count + np.arange(sections))
            count += sections
    faces: list[np.ndarray] = []
    pairs = [(k, k + 1) for k in range(n - 1)] + ([(n - 1, 0)] if closed else [])
    for k0, k1 in pairs:
        a, b = rings[k0], rings[k1]
        if len(a) > 1 and len(b) > 1:
            a1, b1 = np.roll(a, -1), np.roll(b, -1)
            faces.append(np.column_stack([a, b, b1]))
            faces.append(np.column_stack([a, b1, a1]))
        elif len(a) == 1 and len(b) > 1:
            faces.append(np.column_stack([np.full(len(b), a[0]), b, np.roll(b, -1)]))
        elif len(b) == 1 and len(a) > 1:
            faces.append(np.column_stack([a, np.full(len(a), b[0]), np.roll(a, -1)]))
    return _finish(np.vstack(verts), np.vstack(faces), "loft")


def rounded_cylinder_profile(
    radius: float, height: float, fillet_bottom: float, fillet_top: float, n_arc: int = 6
) -> np.ndarray:
    """(r, y) profile of a cylinder on y in [0, height] with rounded bottom/top edges, (N, 2)."""
    corners = np.array([[0.0, 0.0], [radius, 0.0], [radius, height], [0.0, height]])
    return fillet_polyline(corners, [fillet_bottom, fillet_top], n_arc)


def place(mesh: trimesh.Trimesh, axis: Sequence[float], origin: Sequence[float]) -> trimesh.Trimesh:
    """Rotate a mesh built along +y so that +y maps to ``axis``, then move its origin there."""
    out = mesh.copy()
    transform = trimesh.geometry.align_vectors([0.0, 1.0, 0.0], np.asarray(axis, dtype=float))
    transform[:3, 3] = origin
    out.apply_transform(transform)
    return out


def rounded_cylinder(
    radius: float,
    length: float,
    origin: Sequence[float],
    axis: Sequence[float],
    fillet: float = 0.0,
    sections: int = 48,
    phase: float = 0.0,
) -> trimesh.Trimesh:
    """Cylinder from ``origin`` along unit ``axis`` for ``length``, both end edges rounded.

    ``phase`` (radians) turns the vertex rings about the axis (see :func:`loft`).
    """
    f = min(fillet, 0.49 * length, 0.99 * radius)
    prof = rounded_cylinder_profile(radius, length, f, f) if f > 0 else None
    if prof is None:
        prof = np.array([[0.0, 0.0], [radius, 0.0], [radius, length], [0.0, length]])
    return place(loft(prof, sections, phase=phase), axis, origin)


def rounded_box(
    extents: ArrayLike,
    radius: float,
    center: Sequence[float] = (0.0, 0.0, 0.0),
    subdivisions: int = 2,
) -> trimesh.Trimesh:
    """Axis-aligned box, all edges and corners rounded by ``radius`` (hull of corner spheres)."""
    e = np.asarray(extents, dtype=float)
    if np.any(e <= 0):
        raise ValueError(f"box extents must be positive, got {e}")
    r = float(np.clip(radius, 1e-6 * e.min(), 0.499 * e.min()))
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=r).vertices
    half = e / 2 - r
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    pts = (signs[:, None, :] * half + sphere[None]).reshape(-1, 3) + np.asarray(center)
    hull = trimesh.convex.convex_hull(pts)
    return _finish(hull.vertices, hull.faces, "rounded_box")


def rounded_slab(
    extents: Sequence[float],
    plan_radius: float,
    edge_radius: float,
    center: Sequence[float] = (0.0, 0.0, 0.0),
    sections: int = 12,
) -> trimesh.Trimesh:
    """Axis-aligned box whose four vertical (y) edges are rounded by ``plan_radius`` and whose
    top and bottom edges are rounded by ``edge_radius`` (convex hull of four filleted pucks;
    the edge radius is capped at 0.8 x the plan radius so the top and bottom stay flat).

    Suits plates (laptop base and lid, camera bodies): a plan radius larger than half the
    thickness, which :func:`rounded_box` cannot give.
    """
    e = np.asarray(extents, dtype=float)
    if np.any(e <= 0):
        raise ValueError(f"slab extents must be positive, got {e}")
    rc = float(np.clip(plan_radius, 1e-6 * e.min(), 0.499 * min(e[0], e[2])))
    # edge radius < plan radius, so that top and bottom keep a flat face to rest on
    fe = float(np.clip(edge_radius, 0.0, min(0.499 * e[1], 0.8 * rc)))
    prof = rounded_cylinder_profile(rc, e[1], fe, fe, n_arc=5) if fe > 0 else None
    if prof is None:
        prof = np.array([[0.0, 0.0], [rc, 0.0], [rc, e[1]], [0.0, e[1]]])
    prof = prof[prof[:, 0] > 0]  # the flat faces are spanned by the rings next to the axis
    t = 2 * np.pi * np.arange(4 * sections) / (4 * sections)  # quarter turns land on the axes
    ring = np.column_stack([np.cos(t), np.sin(t)])
    puck = np.concatenate(
        [np.column_stack([r * ring[:, 0], np.full(len(t), y), r * ring[:, 1]]) for r, y in prof]
    )
    puck[:, 1] -= e[1] / 2
    half = np.array([e[0] / 2 - rc, 0.0, e[2] / 2 - rc])
    signs = np.array([[sx, 0.0, sz] for sx in (-1, 1) for sz in (-1, 1)])
    pts = (signs[:, None, :] * half + puck[None]).reshape(-1, 3) + np.asarray(center)
    return hull(pts)


def sweep_tube(
    path: np.ndarray,
    radius_normal: float,
    radius_binormal: float,
    sections: int = 16,
    binormal_hint: Sequence[float] = (0.0, 0.0, 1.0),
    phase: float = 0.0,
) -> trimesh.Trimesh:
    """Sweep an ellipse along a 3D polyline (K, 3) into a capped, watertight tube.

    The ellipse has semi-axis ``radius_normal`` along the path normal and ``radius_binormal``
    along the binormal; frames are parallel-transported from one whose binormal is closest to
    ``binormal_hint`` (for a path in the xy plane and hint +z, the binormal stays +z). The
    path's radius of curvature must exceed ``radius_normal`` or the tube folds on itself.
    ``phase`` (radians) turns the section's vertices about the path, e.g. half a step so that
    none lies in the path's plane (where a lofted part it is unioned with has its seams).
    """
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
        raise ValueError(f"path must have shape (K >= 2, 3), got {p.shape}")
    t = np.gradient(p, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    hint = np.asarray(binormal_hint, dtype=float)
    n0 = np.cross(hint, t[0])
    if np.linalg.norm(n0) < 1e-9:
        raise ValueError("binormal_hint is parallel to the path's start tangent")
    normals = np.empty_like(p)
    normals[0] = n0 / np.linalg.norm(n0)
    for k in range(1, len(p)):
        v = normals[k - 1] - np.dot(normals[k - 1], t[k]) * t[k]
        normals[k] = v / np.linalg.norm(v)
    binormals = np.cross(t, normals)
    phi = 2 * np.pi * np.arange(sections) / sections + phase
    ring = (
        p[:, None, :]
        + radius_normal * np.cos(phi)[None, :, None] * normals[:, None, :]
        + radius_binormal * np.sin(phi)[None, :, None] * binormals[:, None, :]
    )
    verts = np.vstack([ring.reshape(-1, 3), p[:1], p[-1:]])
    idx = np.arange(len(p) * sections).reshape(len(p), sections)
    a, b = idx[:-1], idx[1:]
    a1, b1 = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    side = np.concatenate(
        [np.stack([a, b, b1], -1).reshape(-1, 3), np.stack([a, b1, a1], -1).reshape(-1, 3)]
    )
    c0, c1 = len(p) * sections, len(p) * sections + 1
    cap0 = np.column_stack([np.full(sections, c0), idx[0], np.roll(idx[0], -1)])
    cap1 = np.column_stack([np.full(sections, c1), np.roll(idx[-1], -1), idx[-1]])
    return _finish(verts, np.vstack([side, cap0, cap1]), "sweep_tube")


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of points (N, 3) as a watertight mesh."""
    h = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    return _finish(h.vertices, h.faces, "hull")
