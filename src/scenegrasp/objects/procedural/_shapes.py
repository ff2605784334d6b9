"""Watertight building blocks for the procedural generators.

Lathe solids (:func:`loft`: a 2D (r, y) profile swept around the y axis, with a circular or
superellipse cross-section), swept tubes, rounded boxes and cylinders, 2D profile helpers (arcs,
fillets, offsets, loop removal) and boolean union/difference through manifold3d (called
directly, in float64). Every solid returned here is closed, consistently wound and has positive
volume; units are whatever the caller uses.
"""

from __future__ import annotations

from collections.abc import Sequence

import manifold3d
import numpy as np
import trimesh
from numpy.typing import ArrayLike

_AXIS_EPS = 1e-12


# --------------------------------------------------------------------------------------------
# 2D profile helpers ((r, y) points, shape (N, 2))
# --------------------------------------------------------------------------------------------


def arc(center: ArrayLike, radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """Points on a circular arc from angle ``a0`` to ``a1`` (radians, inclusive), shape (n, 2)."""
    if n < 2:
        raise ValueError(f"an arc needs at least 2 points, got {n}")
    t = np.linspace(a0, a1, n)
    c = np.asarray(center, dtype=np.float64)
    return np.column_stack([c[0] + radius * np.cos(t), c[1] + radius * np.sin(t)])


def polyline_length(points: np.ndarray) -> float:
    """Total length of a polyline of shape (N, D)."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """Resample a polyline (N, D) to ``n`` points evenly spaced by arc length, shape (n, D)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, d]) for d in range(points.shape[1])])


def offset_polyline(points: np.ndarray, distance: float) -> np.ndarray:
    """Offset an open 2D polyline (N, 2) by ``distance`` along its left normal, shape (M, 2).

    The left normal of direction (dx, dy) is (-dy, dx). Vertex normals average the adjacent
    segment normals (mitred), so the offset stays at ``distance`` from each segment; where the
    curve bends tighter than ``distance`` the loops this makes are cut out (:func:`untangle`),
    so M <= N points come back.
    """
    d = np.diff(points, axis=0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    seg_n = np.column_stack([-d[:, 1], d[:, 0]])
    vn = np.empty_like(points)
    vn[0], vn[-1] = seg_n[0], seg_n[-1]
    mid = seg_n[:-1] + seg_n[1:]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    # mitre: scale so that the offset is `distance` from both adjacent segments
    cos_half = np.sum(mid * seg_n[1:], axis=1, keepdims=True)
    vn[1:-1] = mid / np.clip(cos_half, 0.5, None)
    return untangle(points + distance * vn)


def untangle(points: np.ndarray) -> np.ndarray:
    """Cut the loops out of a self-intersecting open 2D polyline (N, 2), shape (M, 2).

    Offsetting a curve towards the inside of a bend tighter than the offset distance makes a
    small "swallowtail" loop; each loop is replaced by the crossing point of its two segments.
    """
    p = np.asarray(points, dtype=float)
    while len(p) >= 4:
        seg = np.stack([p[:-1], p[1:]], axis=1)
        hit = np.triu(_segments_cross(seg), k=2)
        if not hit.any():
            break
        i, j = np.argwhere(hit)[0]
        (a, b), (c, d) = seg[i], seg[j]
        den = (b[0] - a[0]) * (d[1] - c[1]) - (b[1] - a[1]) * (d[0] - c[0])
        if abs(den) < 1e-15:  # collinear overlap: drop the points in between
            x = p[i + 1]
        else:
            u = ((c[0] - a[0]) * (d[1] - c[1]) - (c[1] - a[1]) * (d[0] - c[0])) / den
            x = a + u * (b - a)
        p = np.vstack([p[: i + 1], x[None], p[j + 1 :]])
    return p


def fillet_polyline(points: np.ndarray, radii: Sequence[float], n_arc: int = 8) -> np.ndarray:
    """Round the interior corners of a 2D polyline (K, 2) with circular arcs.

    ``radii`` has one radius per interior corner (K - 2); 0 keeps the corner sharp. Each radius
    is reduced where needed so that fillets never overlap (each uses at most half of a shared
    segment, or all of an end segment); one that would leave only a sliver of straight segment
    is grown to use all of it, and one below 1e-4 of the outline's size is dropped, so no two
    output points nearly coincide. Returns shape (M, 2).
    """
    p = np.asarray(points, dtype=float)
    if len(radii) != len(p) - 2:
        raise ValueError(f"need {len(p) - 2} fillet radii for {len(p)} points, got {len(radii)}")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    size = float(np.ptp(p, axis=0).max())
    out = [p[0]]
    for k in range(1, len(p) - 1):
        u_in = (p[k] - p[k - 1]) / seg[k - 1]
        u_out = (p[k + 1] - p[k]) / seg[k]
        turn = np.arccos(np.clip(np.dot(u_in, u_out), -1.0, 1.0))
        if radii[k - 1] <= 0 or turn < 1e-6:
            out.append(p[k])
            continue
        avail_in = seg[k - 1] if k == 1 else seg[k - 1] / 2
        avail_out = seg[k] if k == len(p) - 2 else seg[k] / 2
        avail = min(avail_in, avail_out)
        tan_len = min(radii[k - 1] * np.tan(turn / 2), avail)
        if avail - tan_len < 0.05 * tan_len:
            # snap: a sliver of straight segment left between fillets gives nearly coincident
            # points, which later trouble swept tubes and booleans (float32 in manifold)
            tan_len = avail
        r = tan_len / np.tan(turn / 2)
        if r < 1e-4 * size:  # a fillet this small only adds nearly coincident points
            out.append(p[k])
            continue
        a = p[k] - u_in * tan_len
        b = p[k] + u_out * tan_len
        cross = u_in[0] * u_out[1] - u_in[1] * u_out[0]
        normal_in = np.array([-u_in[1], u_in[0]]) * np.sign(cross)
        c = a + normal_in * r
        a0 = np.arctan2(a[1] - c[1], a[0] - c[0])
        a1 = np.arctan2(b[1] - c[1], b[0] - c[0])
        da = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
        out.extend(arc(c, r, a0, a0 + da, n_arc))
    out.append(p[-1])
    res = np.asarray(out)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(res, axis=0), axis=1) > 1e-12])
    return res[keep]


def _segments_cross(s: np.ndarray) -> np.ndarray:
    """Pairwise proper-or-touching intersection of 2D segments s (S, 2, 2) -> bool (S, S)."""
    a, b = s[:, None, 0], s[:, None, 1]
    c, d = s[None, :, 0], s[None, :, 1]

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    def on_segment(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        # r lies within the bounding box of segment pq (used when p, q, r are collinear)
        return (
            (np.minimum(p[..., 0], q[..., 0]) - tol <= r[..., 0])
            & (r[..., 0] <= np.maximum(p[..., 0], q[..., 0]) + tol)
            & (np.minimum(p[..., 1], q[..., 1]) - tol <= r[..., 1])
            & (r[..., 1] <= np.maximum(p[..., 1], q[..., 1]) + tol)
        )

    scale = max(float(np.abs(s).max()), 1.0)
    tol = 1e-12 * scale
    eps = 1e-12 * scale * scale
    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)
    touch = (
        ((np.abs(o1) <= eps) & on_segment(a, b, c))
        | ((np.abs(o2) <= eps) & on_segment(a, b, d))
        | ((np.abs(o3) <= eps) & on_segment(c, d, a))
        | ((np.abs(o4) <= eps) & on_segment(c, d, b))
    )
    return proper | touch


def check_profile(profile: np.ndarray, closed: bool = False) -> None:
    """Raise ValueError unless ``profile`` (N, 2) is a simple (r, y) curve with r >= 0.

    Open profiles must start and end on the axis (r = 0) and stay off it in between.
    """
    p = np.asarray(profile, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ValueError(f"profile must have shape (N >= 3, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("profile has non-finite points")
    if np.any(p[:, 0] < -_AXIS_EPS):
        raise ValueError(f"profile has negative radius (min r = {p[:, 0].min():g})")
    if not closed:
        if abs(p[0, 0]) > _AXIS_EPS or abs(p[-1, 0]) > _AXIS_EPS:
            raise ValueError("an open profile must start and end on the axis (r = 0)")
        if np.any(p[1:-1, 0] <= _AXIS_EPS):
            raise ValueError("an open profile may touch the axis only at its two ends")
    elif np.any(p[:, 0] <= _AXIS_EPS):
        raise ValueError("a closed (ring) profile must not touch the axis")
    if np.any(np.linalg.norm(np.diff(p, axis=0), axis=1) <= 1e-12):
        raise ValueError("profile has repeated consecutive points")
    pts = np.vstack([p, p[:1]]) if closed else p
    seg = np.stack([pts[:-1], pts[1:]], axis=1)
    hit = _segments_cross(seg)
    n = len(seg)
    i, j = np.triu_indices(n, k=2)
    if closed:  # first and last segments share a vertex
        keep = ~((i == 0) & (j == n - 1))
        i, j = i[keep], j[keep]
    bad = hit[i, j]
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(f"profile self-intersects (segments {i[k]} and {j[k]})")


# --------------------------------------------------------------------------------------------
# Solids
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Booleans
# --------------------------------------------------------------------------------------------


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
