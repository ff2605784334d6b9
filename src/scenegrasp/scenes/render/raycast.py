"""Primary rays through embree: pixel rays, the two camera-frame scenes and image footprints."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from scenegrasp.geometry.camera import Intrinsics
from scenegrasp.geometry.embree_bvh import EmbreeBVH
from scenegrasp.scenes.render.inputs import BackgroundSurface, RenderObject


@functools.lru_cache(maxsize=4)
def _pixel_rays(intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Primary rays of every pixel centre, row-major (pixel ``(u, v)`` is ray ``v * W + u``).

    Returns:
        ``(origins, directions)``: (H*W, 3) float32 zeros and (H*W, 3) float32 ``K^-1 [u, v, 1]``
        (z = 1, so a hit's ray parameter is its z-depth). Read-only (cached per intrinsics).
    """
    k = intrinsics
    v, u = np.mgrid[0 : k.height, 0 : k.width]
    d = np.empty((k.height * k.width, 3), dtype=np.float32)
    d[:, 0] = ((u.ravel() - k.cx) / k.fx).astype(np.float32)
    d[:, 1] = ((v.ravel() - k.cy) / k.fy).astype(np.float32)
    d[:, 2] = 1.0
    o = np.zeros_like(d)
    d.flags.writeable = False
    o.flags.writeable = False
    return o, d


def _take_rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` for an (N, C) array and (K,) indices (``np.take`` is ~4x faster)."""
    return np.take(a, idx, axis=0)


def _put_rows(a: np.ndarray, idx: np.ndarray, values: np.ndarray) -> None:
    """``a[idx] = values`` in place for a C-contiguous (N, C) array, (K,) distinct indices.

    Rows are written as opaque C-item records: ~2x faster than 2-D fancy assignment.
    """
    record = np.dtype((np.void, a.shape[1] * a.itemsize))
    rows = np.ascontiguousarray(np.broadcast_to(values, (len(idx), a.shape[1])), dtype=a.dtype)
    a.view(record).reshape(-1)[idx] = rows.view(record).reshape(-1)


# ------------------------------------------------------------------------------ geometry
@dataclass
class _Geometry:
    """Every surface's mesh in the camera frame, the objects first (surface ``k < n_objects`` is
    object ``k``, the others the background surfaces in order)."""

    vertices: list[np.ndarray]  # per surface (V_k, 3) float64
    faces: list[np.ndarray]  # per surface (F_k, 3) int indices into its vertices
    n_objects: int


def _assemble(
    objects: Sequence[RenderObject], background: Sequence[BackgroundSurface]
) -> _Geometry:
    vertices = [o.camera_vertices() for o in objects]
    vertices += [np.asarray(b.mesh.vertices, dtype=np.float64) for b in background]
    faces = [np.asarray(o.mesh.faces) for o in objects]
    faces += [np.asarray(b.mesh.faces) for b in background]
    return _Geometry(vertices=vertices, faces=faces, n_objects=len(objects))


# Most primary rays of a table-top frame only see the table or the floor (a few big triangles),
# and most shadow rays left after culling start on the table and can only be blocked by objects.
# With one scene for the objects and one for the background surfaces each ray tests only what
# it can hit: every primary ray goes to the small background scene, and only those whose pixel
# lies in an object's image footprint go to the object scene (with the background hit as their
# far limit). Each triangle's hit is computed as in one joint scene, so the result is the same.
# The primary background scene also leaves out the faces of closed convex surfaces (the table
# slab, the floor) that turn away from the camera: a ray from outside meets a front face first.
@dataclass
class _Scenes:
    """The frame's embree scenes (None where they would be empty).

    ``objects`` has geometry ``k`` = object ``k``; ``background`` the background faces that
    primary rays may meet first, geometry ``j`` = surface ``background_surfaces[j]``;
    ``background_all`` every background face, for shadow rays (only built with shadows).
    """

    objects: EmbreeBVH | None
    background: EmbreeBVH | None
    background_surfaces: np.ndarray
    background_all: EmbreeBVH | None


def _build_scenes(geom: _Geometry, shadows: bool) -> _Scenes:
    """The embree scenes of a frame (``background_all`` only with ``shadows``)."""
    meshes = list(zip(geom.vertices, geom.faces))
    objects = EmbreeBVH(meshes[: geom.n_objects]) if geom.n_objects else None
    seen, surfaces = [], []
    for k, (vertices, faces) in enumerate(meshes[geom.n_objects :], start=geom.n_objects):
        keep = ~_hidden_back_faces(vertices, faces)
        if keep.any():
            seen.append((vertices, faces[keep]))
            surfaces.append(k)
    background = EmbreeBVH(seen) if seen else None
    background_all = None
    if shadows and len(meshes) > geom.n_objects:
        background_all = EmbreeBVH(meshes[geom.n_objects :])
    return _Scenes(objects, background, np.asarray(surfaces, dtype=np.int64), background_all)


def _hidden_back_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool: faces (F, 3) that no primary ray meets first, i.e. the faces turned away from
    the camera (at the origin) of a closed convex surface the camera is outside of; none for
    any other surface."""
    tri = vertices[faces]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1)
    none = np.zeros(len(faces), dtype=bool)
    if np.any(length <= 1e-12) or not _is_closed(faces):
        return none
    n /= length[:, None]
    height = vertices @ n.T - np.einsum("ij,ij->i", n, tri[:, 0])  # (V, F) above each face
    if height.max() > 1e-9 * max(float(np.ptp(vertices, axis=0).max()), 1.0):
        return none  # not convex, or not oriented outwards
    away = np.einsum("ij,ij->i", n, tri[:, 0]) > 0  # the camera is behind the face's plane
    return away if not away.all() else none  # all away: the camera is inside


def _is_closed(faces: np.ndarray) -> bool:
    """Every directed edge of the faces (F, 3) occurs once, and so does its reverse."""
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).astype(np.int64)
    m = int(e.max()) + 1
    forward, backward = np.sort(e[:, 0] * m + e[:, 1]), np.sort(e[:, 1] * m + e[:, 0])
    return bool(np.all(forward[1:] != forward[:-1]) and np.array_equal(forward, backward))


def _bounding_spheres(geom: _Geometry) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) float64 centres (of the bounding boxes) and (M,) radii of the objects' vertices."""
    centers, radii = np.zeros((geom.n_objects, 3)), np.zeros(geom.n_objects)
    for k, v in enumerate(geom.vertices[: geom.n_objects]):
        centers[k] = (v.min(axis=0) + v.max(axis=0)) / 2.0
        d = v - centers[k]
        radii[k] = np.sqrt(np.einsum("ij,ij->i", d, d).max())
    return centers, radii


def _slope_range(a: float, z: float, r: float) -> tuple[float, float] | None:
    """Slopes ``s`` of the half-lines ``t (s, 1)``, ``t > 0``, that meet the disc of centre
    ``(a, z)`` and radius ``r``: ``(lo, hi)`` (possibly infinite), or None if there are none.

    A ray ``t (s_x, s_y, 1)`` can only meet a sphere if both of its projections (onto the
    x-z and the y-z plane) meet the sphere's projection, a disc of the same radius.
    """
    rho = float(np.hypot(a, z))
    if rho <= r:  # the camera is inside: every direction
        return -np.inf, np.inf
    phi, alpha = float(np.arctan2(a, z)), float(np.arcsin(r / rho))
    lo, hi = phi - alpha, phi + alpha  # angles from +z; alpha <= pi/2, so no wrap-around counts
    half = np.pi / 2
    if lo >= half or hi <= -half:
        return None
    return (np.tan(lo) if lo > -half else -np.inf), (np.tan(hi) if hi < half else np.inf)


def _pixel_span(slopes: tuple[float, float], f: float, c: float, size: int) -> slice:
    """Pixels ``i`` (0..size-1) with ``(i - c) / f`` in ``slopes``, one pixel of margin."""
    lo = 0 if np.isinf(slopes[0]) else max(int(np.ceil(c + f * slopes[0])) - 1, 0)
    hi = size if np.isinf(slopes[1]) else min(int(np.floor(c + f * slopes[1])) + 2, size)
    return slice(lo, max(hi, lo))


def _object_footprint(
    geom: _Geometry, spheres: tuple[np.ndarray, np.ndarray], intrinsics: Intrinsics
) -> np.ndarray:
    """(H*W,) bool, row-major: pixels whose primary ray may meet an object.

    Per object, the bounding rectangle of its projected vertices when they all lie in front of
    the camera (the projection of every triangle is then inside their convex hull), else that
    of its bounding sphere (``spheres``: (M, 3) centres, (M,) radii).
    """
    k = intrinsics
    image = np.zeros(k.shape, dtype=bool)
    for v, c, r in zip(geom.vertices[: geom.n_objects], *spheres):
        sx: tuple[float, float] | None
        sy: tuple[float, float] | None
        if v[:, 2].min() > 1e-6:
            sx, sy = _ratio_range(v[:, 0], v[:, 2]), _ratio_range(v[:, 1], v[:, 2])
        else:
            r_safe = r * (1.0 + 1e-6) + 1e-6  # float32 vertices may lie a hair outside
            sx, sy = _slope_range(c[0], c[2], r_safe), _slope_range(c[1], c[2], r_safe)
        if sx is not None and sy is not None:
            rows, cols = _pixel_span(sy, k.fy, k.cy, k.height), _pixel_span(sx, k.fx, k.cx, k.width)
            image[rows, cols] = True
    return image.reshape(-1)


def _ratio_range(a: np.ndarray, z: np.ndarray) -> tuple[float, float]:
    """``(min, max)`` of ``a / z`` over (V,) coordinates, ``z > 0``."""
    ratio = a / z
    return float(ratio.min()), float(ratio.max())


@dataclass
class _Hits:
    """The primary rays' hits, dense over the ``N = H * W`` pixels (row-major)."""

    hit: np.ndarray  # (N,) bool, the ray hit a surface
    surface: np.ndarray  # (N,) int64 surface index (objects first, then backgrounds), -1 = miss
    depth: np.ndarray  # (N,) float32 z-depth, 0 = miss
    points: np.ndarray  # (N, 3) float32 camera-frame hit points, 0 at misses
    normals: np.ndarray  # (N, 3) float32 unit face normals facing the camera, 0 at misses
    _pixels: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def pixels(self, surface: int) -> np.ndarray:
        """(K,) ascending indices of the pixels of ``surface`` (computed once)."""
        if surface not in self._pixels:
            self._pixels[surface] = np.flatnonzero(self.surface == surface)
        return self._pixels[surface]


def _cast_primary(
    scenes: _Scenes, origins: np.ndarray, directions: np.ndarray, footprint: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first hit of each primary ray (N, 3) over both scenes; object rays only where
    ``footprint`` (N,) bool.

    Returns:
        (N,) int64 surface index (-1 = miss), (N,) float32 ray parameter (garbage at misses),
        (N, 3) float32 geometric normal (0 at misses).
    """
    n = len(directions)
    if scenes.background is not None:
        res = scenes.background.first_hits(origins, directions)
        surface = np.append(scenes.background_surfaces, -1)[res["geomID"]]  # geomID -1: miss
        tfar, ng = res["tfar"], res["Ng"]
    else:
        surface = np.full(n, -1, dtype=np.int64)
        tfar = np.full(n, np.inf, dtype=np.float32)
        ng = np.zeros((n, 3), dtype=np.float32)
    idx = np.flatnonzero(footprint)
    if scenes.objects is not None and len(idx):
        res = scenes.objects.first_hits(origins[: len(idx)], _take_rows(directions, idx), tfar[idx])
        found = np.flatnonzero(res["geomID"] >= 0)
        rays = idx[found]
        surface[rays] = res["geomID"][found]  # object k is geometry k
        tfar[rays] = res["tfar"][found]
        _put_rows(ng, rays, _take_rows(res["Ng"], found))
    return surface, tfar, ng


def _primary_hits(scenes: _Scenes, intrinsics: Intrinsics, footprint: np.ndarray) -> _Hits:
    """Every pixel's first hit; ``footprint`` (H*W,) bool: the pixels that may see an object."""
    origins, directions = _pixel_rays(intrinsics)  # origins are all zeros
    surface, depth, n = _cast_primary(scenes, origins, directions, footprint)
    hit = surface >= 0
    depth[~hit] = 0.0  # directions have z = 1, so the ray parameter is the z-depth
    points = directions * depth[:, None]
    norm2 = np.einsum("ij,ij->i", n, n)
    facing = np.einsum("ij,ij->i", n, directions)
    # One scale per ray: normalise and turn against the view ray (the camera is the origin).
    # embree returns n = 0 at misses, so n * k = 0 there whatever k is.
    np.maximum(norm2, 1e-30, out=norm2)
    k = np.divide(np.float32(1.0), np.sqrt(norm2, out=norm2), out=norm2)
    np.negative(k, out=k, where=facing > 0)
    n *= k[:, None]
    return _Hits(hit=hit, surface=surface, depth=depth, points=points, normals=n)
