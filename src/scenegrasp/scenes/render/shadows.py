"""Shadow rays per light, with conservative culling of rays that cannot be blocked."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenegrasp.scenes.render.raycast import _Geometry, _Scenes, _take_rows

# Most shadow rays of a table-top frame start on the table and escape: casting them all costs as
# much as the primary rays. Rays that provably cannot be blocked are skipped, conservatively:
# an object can only block a ray that passes through its bounding sphere and, seen along the
# light, through the bounding rectangle of its vertices, and a background
# surface cannot block a ray that starts outside one of its supporting planes (a plane with every
# vertex of the surface on its inner side) and moves away from it; this also rules out a convex
# or planar surface shadowing itself.
_CULL_GRID = 256  # cells along the longer side of the light-space grid of object discs
_MAX_PLANE_FACES = 256  # background meshes with more faces use their bounding-box planes only
_PLANES_PER_SURFACE = 2  # supporting planes of a background surface tested per shadow ray


@dataclass
class _Occluders:
    """What can block shadow rays, for culling them (camera frame, float64)."""

    centers: np.ndarray  # (M, 3) bounding-sphere centres of the objects
    radii: np.ndarray  # (M,) bounding-sphere radii
    vertices: list[np.ndarray]  # per object (V_k, 3)
    planes: list[tuple[np.ndarray, np.ndarray]]  # per background surface: (P, 3) n, (P,) d


def _supporting_planes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planes ``n . x = d`` (unit ``n``) with every vertex on the side ``n . x <= d``.

    Any direction gives one at the largest vertex height; the directions used are the six axes
    and, for small meshes, the face normals both ways (the tight planes of a convex or flat
    surface: a table slab, a floor). Returns deduplicated (P, 3) normals and (P,) offsets.
    """
    directions = [np.vstack([np.eye(3), -np.eye(3)])]
    if len(faces) <= _MAX_PLANE_FACES:
        tri = vertices[faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1)
        keep = length > 1e-12
        n = n[keep] / length[keep, None]
        directions += [n, -n]
    normals = np.vstack(directions)
    _, first = np.unique(np.round(normals, 9), axis=0, return_index=True)
    normals = normals[np.sort(first)]
    return normals, (vertices @ normals.T).max(axis=0)


def _occluders(geom: _Geometry, spheres: tuple[np.ndarray, np.ndarray]) -> _Occluders:
    """The objects' bounding ``spheres`` (centres, radii) and the background surfaces'
    supporting planes."""
    background = zip(geom.vertices[geom.n_objects :], geom.faces[geom.n_objects :])
    planes = [_supporting_planes(v, f) for v, f in background]
    vertices = geom.vertices[: geom.n_objects]
    return _Occluders(centers=spheres[0], radii=spheres[1], vertices=vertices, planes=planes)


def _light_basis(light: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal vectors perpendicular to the unit ``light`` (3,)."""
    helper = np.eye(3)[int(np.argmin(np.abs(light)))]
    a = np.cross(light, helper)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(light, a)])


def _near_objects(origins: np.ndarray, light: np.ndarray, occ: _Occluders) -> np.ndarray:
    """(N,) bool: the line through each origin (N, 3) along ``light`` may cross an object.

    Lines and objects are projected onto the plane perpendicular to the light; each object's
    bounding-sphere disc, cut to the bounding rectangle of its projected vertices, is rasterised
    conservatively into a coarse grid that the projected origins look up.
    """
    if not len(occ.radii):
        return np.zeros(len(origins), dtype=bool)
    basis = _light_basis(light)
    disc = occ.centers @ basis.T  # (M, 2)
    lo = (disc - occ.radii[:, None]).min(axis=0)
    hi = (disc + occ.radii[:, None]).max(axis=0)
    cell = max(float((hi - lo).max()) / _CULL_GRID, 1e-6)
    shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
    grid = np.zeros(shape, dtype=bool)
    margin = 0.01 * cell + 1e-5  # float32 vertices and lookups below
    for c, r, v in zip(disc, occ.radii + margin, occ.vertices):
        projected = v @ basis.T
        box_lo = np.maximum(projected.min(axis=0) - margin, c - r)
        box_hi = np.minimum(projected.max(axis=0) + margin, c + r)
        i0 = np.maximum(np.floor((box_lo - lo) / cell).astype(np.int64), 0)
        i1 = np.minimum(np.floor((box_hi - lo) / cell).astype(np.int64) + 1, shape)
        ia, ib = np.arange(i0[0], i1[0]), np.arange(i0[1], i1[1])
        # distance from the disc centre to the nearest point of each cell
        da = np.clip(c[0], lo[0] + ia * cell, lo[0] + (ia + 1) * cell) - c[0]
        db = np.clip(c[1], lo[1] + ib * cell, lo[1] + (ib + 1) * cell) - c[1]
        grid[np.ix_(ia, ib)] |= da[:, None] ** 2 + db[None, :] ** 2 <= r * r
    # The origins' cells, shifted by one into the grid padded with empty cells, so that clipping
    # sends the origins outside the grid to an empty cell.
    padded = np.zeros(shape + 2, dtype=bool)
    padded[1:-1, 1:-1] = grid
    flat = np.zeros(len(origins), dtype=np.int32)
    for axis in (0, 1):  # 1-D columns: ~2x faster than (N, 2) arithmetic
        x = origins @ (basis[axis] / cell).astype(np.float32)
        x -= np.float32(lo[axis] / cell - 1.0)
        np.clip(x, 0.0, shape[axis] + 1, out=x)
        if axis == 1:
            flat *= shape[1] + 2
        flat += x.astype(np.int32)  # x >= 0: truncation is floor
    return padded.reshape(-1).take(flat)


def _may_be_blocked(
    origins: np.ndarray, light: np.ndarray, occ: _Occluders
) -> tuple[np.ndarray, np.ndarray]:
    """Whether the shadow ray from each origin (N, 3) towards ``light`` (3,) may be blocked.

    Returns:
        (N,) bool each: by an object, by a background surface; False only where it provably is
        not (see the comment above :data:`_CULL_GRID`).
    """
    by_objects = _near_objects(origins, light, occ)
    by_background = np.zeros(len(origins), dtype=bool)
    sample = origins[:: max(1, len(origins) // 4096)]
    for normals, offsets in occ.planes:
        # Only planes facing the light help: a ray that starts above one never comes back down
        # to it. Testing every plane costs more than it culls, so use the few that separate
        # the most of a sample of the origins. The 1 um margin is far above float32 round-off
        # and far below SHADOW_OFFSET.
        limits = offsets + 1e-6
        usable = np.flatnonzero(normals @ light >= 0)
        counts = np.count_nonzero(sample @ normals[usable].T > limits[usable], axis=0)
        order = np.argsort(-counts)[:_PLANES_PER_SURFACE]
        best = usable[order[counts[order] > 0]]
        if not len(best):
            by_background[:] = True
            break
        separated = np.zeros(len(origins), dtype=bool)
        for j in best:
            separated |= origins @ normals[j].astype(np.float32) > np.float32(limits[j])
        by_background |= ~separated
    return by_objects, by_background


def _shadow(
    ndl: np.ndarray, light: np.ndarray, origins: np.ndarray, scenes: _Scenes, occluders: _Occluders
) -> None:
    """Zero ``ndl`` (N,) in place where the lit pixel's shadow ray towards ``light`` is blocked.

    Rays start at ``origins`` (N, 3) (the hit points a hair off the surface, see
    :data:`SHADOW_OFFSET`); those that cannot be blocked are culled, the rest go to embree in
    one batched occlusion query per scene: the objects, then the background for the rays that
    may meet a background surface and are not blocked yet.
    """
    lit = ndl > 0
    if not lit.any():
        return
    by_objects, by_background = _may_be_blocked(origins, light.astype(np.float64), occluders)
    blocked = np.zeros(len(ndl), dtype=bool)
    for scene, may in ((scenes.objects, by_objects), (scenes.background_all, by_background)):
        cast = np.flatnonzero(lit & may & ~blocked)
        if scene is not None and len(cast):
            blocked[cast[scene.occluded(_take_rows(origins, cast), light)]] = True
    ndl[blocked] = 0.0
