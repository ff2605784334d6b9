"""CPU ray-cast renderer of a posed multi-object scene: colour, depth, mask, classes, NOCS map.

One frame is rendered by casting one primary ray per pixel into two embree scenes built in the
camera frame, one over the instances and one over the background surfaces (a ray meets the
nearer of the two hits), then shading the hits with ambient + Lambert (+ optional Blinn-Phong)
light from directional lights, with batched shadow queries per light. Only the pixels inside an
instance's image footprint cast into the instance scene. Shadow rays that provably escape
(outside every object's bounding-sphere cylinder and above a supporting plane of every
background surface) are culled first, which leaves roughly a quarter of a table-top frame's rays
to embree; the rest only test the scene(s) they may meet.

embree is driven through ``embreex`` directly (the package trimesh's ray module wraps): one call
returns the hit face, the ray parameter and the geometric normal of every pixel, and occlusion
queries stop at the first blocker. ``trimesh.ray.has_embree`` decides whether it is available.

Conventions (shared with :mod:`scenegrasp.nocs.frame` and :mod:`scenegrasp.geometry.camera`):

* camera frame: OpenCV axes, ``x`` right, ``y`` down, ``z`` forward; the camera sits at the origin;
* pixel ``(u, v)`` is column ``u``, row ``v``; integer coordinates are pixel centres; the primary
  ray of a pixel has direction ``K^-1 [u, v, 1]`` (so its ray parameter is the z-depth);
* an instance's pose maps canonical points to camera points: ``p_cam = t + R @ (s * p_can)``,
  ``s`` the metric bounding-box diagonal; its mesh is given in the canonical frame;
* ``depth`` is the z-depth in metres, ``0`` where the ray hits nothing;
* ``mask`` holds the instance id (0..254), :data:`BACKGROUND_ID` (255) on background surfaces
  (table, floor, walls) and misses; ``class_map`` the NOCS class of the instance, 0 elsewhere;
* ``coord`` (NOCS map) is the canonical coordinate of the hit point, ``R^T (p - t) / s``, exact
  for the ray's hit (not interpolated), NaN off the instances;
* normals are flat face normals, turned towards the camera; lights are directional and given by
  the unit direction *towards* the light, in the camera frame;
* colours are linear RGB in [0, 1] (no gamma), written as uint8.

Textures are procedural and evaluated on the canonical coordinates of instance hits (so they
stick to the object when it moves) and on the camera-frame hit point of background surfaces.
"""

from __future__ import annotations

import collections
import functools
import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from scenegrasp.geometry.camera import Intrinsics
from scenegrasp.nocs.frame import BACKGROUND_ID
from scenegrasp.objects.categories import ID_TO_CATEGORY

__all__ = [
    "TEXTURES",
    "Appearance",
    "BackgroundSurface",
    "Lighting",
    "RenderBuffers",
    "RenderObject",
    "render_scene",
    "texture_weight",
]

#: Procedural textures an :class:`Appearance` may use.
TEXTURES = ("plain", "stripes", "checker", "noise")

# Shadow rays start this far (metres) off the surface along its normal: far above float32
# round-off of camera-frame coordinates (~1e-7 m at 1 m), far below any visible contact gap.
SHADOW_OFFSET = 1e-4

# Key light: above the camera (-y), a little to the left (-x) and behind it (-z), so objects on a
# table cast visible shadows down-right of them.
DEFAULT_LIGHT_DIRECTION = (-0.3, -1.0, -0.45)
DEFAULT_LIGHT_INTENSITY = 0.75


# ------------------------------------------------------------------------------ inputs
def _check_rgb(value: Any, name: str) -> tuple[float, float, float]:
    c = np.asarray(value, dtype=np.float64).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)) or c.min() < 0.0 or c.max() > 1.0:
        raise ValueError(f"{name} must be 3 floats in [0, 1], got {value!r}")
    return float(c[0]), float(c[1]), float(c[2])


@dataclass
class Appearance:
    """How a surface looks: base albedo, an optional procedural pattern, optional highlights.

    Attributes:
        color: base albedo, RGB in [0, 1].
        texture: ``"plain"``, ``"stripes"`` (bands along one texture axis), ``"checker"`` (3D
            checkerboard) or ``"noise"`` (smooth value noise blending the two colours).
        texture_color: second colour of the pattern.
        texture_scale: pattern frequency in cycles per unit of the texture coordinates
            (canonical units for instances, metres for background surfaces); one cycle is one
            band of each colour.
        texture_axis: for stripes, the texture coordinate (0, 1, 2 = x, y, z) the bands run along.
        specular: Blinn-Phong weight (0 = matte); highlights are white.
        shininess: Blinn-Phong exponent.
        seed: lattice seed of the ``"noise"`` pattern.
    """

    color: tuple[float, float, float]
    texture: str = "plain"
    texture_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    texture_scale: float = 8.0
    texture_axis: int = 1
    specular: float = 0.0
    shininess: float = 32.0
    seed: int = 0

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError on an invalid field (and normalise the colours to float tuples)."""
        self.color = _check_rgb(self.color, "Appearance.color")
        self.texture_color = _check_rgb(self.texture_color, "Appearance.texture_color")
        if self.texture not in TEXTURES:
            raise ValueError(f"Appearance.texture must be one of {TEXTURES}, got {self.texture!r}")
        if not (np.isfinite(self.texture_scale) and self.texture_scale > 0):
            raise ValueError(f"Appearance.texture_scale must be > 0, got {self.texture_scale}")
        if self.texture_axis not in (0, 1, 2):
            raise ValueError(f"Appearance.texture_axis must be 0, 1 or 2, got {self.texture_axis}")
        if not (np.isfinite(self.specular) and self.specular >= 0):
            raise ValueError(f"Appearance.specular must be >= 0, got {self.specular}")
        if not (np.isfinite(self.shininess) and self.shininess > 0):
            raise ValueError(f"Appearance.shininess must be > 0, got {self.shininess}")


def _check_mesh(mesh: Any, what: str) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{what}: mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"{what}: mesh is empty (no faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{what}: mesh has non-finite vertices")


@dataclass
class RenderObject:
    """One instance, posed in the camera frame: ``p_cam = t + R @ (scale * p_canonical)``.

    Attributes:
        mesh: the mesh in its canonical frame (unit bounding-box diagonal, centred).
        rotation: (3, 3) orthonormal, det +1, canonical -> camera.
        translation: (3,) metres, camera frame.
        scale: metres (bounding-box diagonal), > 0.
        inst_id: its id in the mask, 0..254.
        class_id: NOCS class id 0..6 (0 = distractor).
        appearance: how it looks; textures use its canonical coordinates.
    """

    mesh: trimesh.Trimesh
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    inst_id: int
    class_id: int
    appearance: Appearance

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError on an invalid field (and normalise the pose to float64 arrays)."""
        what = f"object inst_id={self.inst_id}"
        if not (isinstance(self.inst_id, (int, np.integer)) and 0 <= self.inst_id < BACKGROUND_ID):
            raise ValueError(
                f"{what}: inst_id must be an integer in 0..{BACKGROUND_ID - 1} "
                f"({BACKGROUND_ID} marks the background), got {self.inst_id!r}"
            )
        if not (isinstance(self.class_id, (int, np.integer)) and self.class_id in ID_TO_CATEGORY):
            raise ValueError(
                f"{what}: class_id must be a NOCS class id in {sorted(ID_TO_CATEGORY)}, "
                f"got {self.class_id!r}"
            )
        self.inst_id, self.class_id = int(self.inst_id), int(self.class_id)
        _check_mesh(self.mesh, what)
        R = np.asarray(self.rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"{what}: rotation must be a finite 3x3 matrix, got shape {R.shape}")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
            raise ValueError(f"{what}: rotation is not orthonormal with det +1")
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(
                f"{what}: translation must be 3 finite numbers, got {self.translation}"
            )
        s = float(self.scale)
        if not (np.isfinite(s) and s > 0):
            raise ValueError(f"{what}: scale must be finite and > 0, got {self.scale}")
        if not isinstance(self.appearance, Appearance):
            raise ValueError(f"{what}: appearance must be an Appearance")
        self.appearance.validate()
        self.rotation, self.translation, self.scale = R, t, s

    def camera_vertices(self) -> np.ndarray:
        """(V, 3) float64 mesh vertices in the camera frame (metres)."""
        v = np.asarray(self.mesh.vertices, dtype=np.float64)
        return v @ (self.scale * self.rotation).T + self.translation


@dataclass
class BackgroundSurface:
    """A table top, floor or wall: rendered, but not an instance (mask 255, class 0, no NOCS).

    Attributes:
        mesh: already in the camera frame (metres).
        appearance: textures use the camera-frame hit point (metres), or ``texture_frame`` of it.
        texture_frame: optional (4, 4) rigid or affine map from camera-frame points to texture
            coordinates, e.g. ``cam_to_world`` so that the pattern stays put on the table
            across the views of a scene; None = the camera frame itself.
    """

    mesh: trimesh.Trimesh
    appearance: Appearance
    texture_frame: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        _check_mesh(self.mesh, "background surface")
        if not isinstance(self.appearance, Appearance):
            raise ValueError("background surface: appearance must be an Appearance")
        self.appearance.validate()
        if self.texture_frame is not None:
            T = np.asarray(self.texture_frame, dtype=np.float64)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError("background surface: texture_frame must be a finite 4x4 matrix")
            self.texture_frame = T

    def texture_coords(self, points: np.ndarray) -> np.ndarray:
        """(K, 3) camera-frame points -> (K, 3) texture coordinates."""
        if self.texture_frame is None:
            return points
        T = self.texture_frame
        return points @ T[:3, :3].T.astype(points.dtype) + T[:3, 3].astype(points.dtype)


def _default_lights() -> list[tuple[np.ndarray, float]]:
    return [(np.asarray(DEFAULT_LIGHT_DIRECTION, dtype=np.float64), DEFAULT_LIGHT_INTENSITY)]


@dataclass
class Lighting:
    """Ambient light plus directional lights, all in the camera frame.

    Attributes:
        ambient: ambient intensity, >= 0.
        lights: ``(direction, intensity)`` pairs; ``direction`` (3,) points *towards* the light
            (need not be unit length), ``intensity >= 0``. Default: one key light above the camera.
        shadows: cast one shadow ray per light per lit pixel.
        background_color: RGB in [0, 1] of pixels whose ray hits nothing.
    """

    ambient: float = 0.3
    lights: list[tuple[np.ndarray, float]] = field(default_factory=_default_lights)
    shadows: bool = True
    background_color: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        if not (np.isfinite(self.ambient) and self.ambient >= 0):
            raise ValueError(f"Lighting.ambient must be >= 0, got {self.ambient}")
        self.background_color = _check_rgb(self.background_color, "Lighting.background_color")
        for k, light in enumerate(self.lights):
            try:
                direction, intensity = light
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"Lighting.lights[{k}] must be a (direction, intensity) pair"
                ) from exc
            d = np.asarray(direction, dtype=np.float64).reshape(-1)
            if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-12:
                raise ValueError(f"Lighting.lights[{k}]: direction must be a non-zero 3-vector")
            if not (np.isfinite(intensity) and intensity >= 0):
                raise ValueError(f"Lighting.lights[{k}]: intensity must be >= 0, got {intensity}")

    def unit_lights(self) -> list[tuple[np.ndarray, float]]:
        """``(unit direction (3,) float64, intensity)`` per light."""
        out = []
        for direction, intensity in self.lights:
            d = np.asarray(direction, dtype=np.float64).reshape(3)
            out.append((d / np.linalg.norm(d), float(intensity)))
        return out


@dataclass
class RenderBuffers:
    """What :func:`render_scene` produces; ``H, W`` are the intrinsics' image size."""

    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) float32 metres, z-depth, 0 where the ray hits nothing
    mask: np.ndarray  # (H, W) uint8 instance id, 255 on background surfaces and misses
    class_map: np.ndarray  # (H, W) uint8 NOCS class id of the instance, 0 elsewhere
    coord: np.ndarray  # (H, W, 3) float32 canonical coords of the hit, NaN off instances
    normals: np.ndarray  # (H, W, 3) float32 unit normals facing the camera, 0 where no hit
    hit_points: np.ndarray  # (H, W, 3) float32 camera-frame hit points, NaN where no hit


# ------------------------------------------------------------------------------ rays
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


# embreex copies a mesh into embree element by element through Python indexing: a row of a
# 2-D face array costs a view and three numpy scalars, while a tuple in a 1-D object array costs
# about a fifth of that. The tuples of each (canonical, unchanging) object mesh are made once.
_FACE_ROWS_CACHE: collections.OrderedDict[bytes, np.ndarray] = collections.OrderedDict()
_FACE_ROWS_CACHE_SIZE = 64  # meshes (~0.7 MB per 10k faces)


def _face_rows(faces: np.ndarray) -> np.ndarray:
    """(F, 3) int vertex indices -> (F,) object array of ``(v0, v1, v2)`` int tuples (cached by
    content; read-only)."""
    faces = np.ascontiguousarray(faces)
    key = hashlib.blake2b(faces.tobytes(), digest_size=16, person=faces.dtype.str.encode())
    key.update(np.asarray(faces.shape, dtype=np.int64).tobytes())
    digest = key.digest()
    rows = _FACE_ROWS_CACHE.get(digest)
    if rows is not None:
        _FACE_ROWS_CACHE.move_to_end(digest)
        return rows
    ints = list(range(int(faces.max(initial=0)) + 1))  # one int object per index value
    columns = [map(ints.__getitem__, column) for column in faces.T.tolist()]
    rows = np.fromiter(zip(*columns), dtype=object, count=len(faces))
    rows.flags.writeable = False
    _FACE_ROWS_CACHE[digest] = rows
    if len(_FACE_ROWS_CACHE) > _FACE_ROWS_CACHE_SIZE:
        _FACE_ROWS_CACHE.popitem(last=False)
    return rows


class _SceneBVH:
    """One embree scene over triangle meshes: first hits and occlusion queries (float32).

    Mesh ``k`` of the list is embree geometry ``k`` (``geomID``); ``primID`` is a face index
    within it.
    """

    def __init__(self, meshes: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene

        # Robust (watertight) traversal: no rays slip through the edges shared by two triangles.
        self._scene = EmbreeScene(robust=True)
        for vertices, faces in meshes:
            vertices = np.ascontiguousarray(vertices, dtype=np.float32)
            try:
                TriangleMesh(self._scene, vertices, _face_rows(faces))
            except (TypeError, ValueError):  # an embreex that types its index buffer
                TriangleMesh(self._scene, vertices, np.ascontiguousarray(faces, dtype=np.int32))

    def first_hits(
        self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """(N, 3) float32 rays -> dict of (N,) ``geomID``, ``primID`` int32 (-1 = miss),
        ``tfar`` float32 (ray parameter of the hit), ``u, v`` float32 barycentrics and (N, 3)
        ``Ng`` float32 geometric (unnormalised, 0 at misses) normals.

        ``tfar`` (N,) float32, optional: only hits up to it count (a miss keeps it); the returned
        ``tfar`` is that array, overwritten.
        """
        return self._scene.run(origins, directions, dists=tfar, output=1)

    def occluded(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """(N, 3) float32 origins, one (3,) direction -> (N,) bool, something lies along the
        (infinite) ray."""
        if not len(origins):
            return np.zeros(0, dtype=bool)
        # embreex reuses a single-row direction array for every ray (no (N, 3) copy).
        one = np.asarray(direction, dtype=np.float32).reshape(1, 3)
        return self._scene.run(origins, one, query="OCCLUDED") != -1


def _require_embree() -> None:
    if not trimesh.ray.has_embree:
        raise RuntimeError(
            "scene rendering needs embree: install the 'embreex' package "
            "(trimesh.ray.has_embree is False); there is no slow fallback for scenes"
        )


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

    objects: _SceneBVH | None
    background: _SceneBVH | None
    background_surfaces: np.ndarray
    background_all: _SceneBVH | None


def _build_scenes(geom: _Geometry, shadows: bool) -> _Scenes:
    """The embree scenes of a frame (``background_all`` only with ``shadows``)."""
    meshes = list(zip(geom.vertices, geom.faces))
    objects = _SceneBVH(meshes[: geom.n_objects]) if geom.n_objects else None
    seen, surfaces = [], []
    for k, (vertices, faces) in enumerate(meshes[geom.n_objects :], start=geom.n_objects):
        keep = ~_hidden_back_faces(vertices, faces)
        if keep.any():
            seen.append((vertices, faces[keep]))
            surfaces.append(k)
    background = _SceneBVH(seen) if seen else None
    background_all = None
    if shadows and len(meshes) > geom.n_objects:
        background_all = _SceneBVH(meshes[geom.n_objects :])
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


# ------------------------------------------------------------------------------ textures
_NOISE_PERIOD = 32  # lattice cells before the value noise repeats, per axis


@functools.lru_cache(maxsize=32)
def _noise_lattice(seed: int) -> np.ndarray:
    """Random lattice values in [0, 1) of the value noise, packed for 4 gathers per point.

    Entry ``(x * (P + 1) + y) * P + z`` (``x, y`` in ``0..P``, ``z`` in ``0..P-1``) holds the
    float32 pair ``(L[x, y, z], L[x, y, z + 1])`` of the periodic ``P^3`` lattice ``L`` as one
    8-byte item, so one gather fetches both ends of a cell edge along z.
    """
    p = _NOISE_PERIOD
    lattice = np.random.default_rng(seed).random((p, p, p), dtype=np.float32)
    wrap = np.arange(p + 1) % p
    padded = lattice[np.ix_(wrap, wrap, wrap)]  # (P+1)^3, periodic
    pairs = np.stack([padded[:, :, :-1], padded[:, :, 1:]], axis=-1)  # (P+1, P+1, P, 2)
    packed = np.ascontiguousarray(pairs).view(np.float64).reshape(-1)
    packed.flags.writeable = False
    return packed


def _value_noise(q: np.ndarray, seed: int) -> np.ndarray:
    """(K, 3) points -> (K,) float32 smooth value noise in [0, 1] (smoothstep-eased trilinear)."""
    p = _NOISE_PERIOD
    packed = _noise_lattice(seed)
    qt = np.ascontiguousarray(q.T, dtype=np.float32)  # (3, K): contiguous rows are faster
    base = np.floor(qt)
    f = qt - base
    f *= f * (3.0 - 2.0 * f)
    i = base.astype(np.int32) & (p - 1)  # periodic lattice; & also wraps negative cells
    cell = (i[0] * (p + 1) + i[1]) * p + i[2]

    def along_z(dx: int, dy: int) -> np.ndarray:
        ends = packed[cell + (dx * (p + 1) + dy) * p].view(np.float32).reshape(-1, 2)
        return ends[:, 0] + f[2] * (ends[:, 1] - ends[:, 0])

    z00, z01, z10, z11 = along_z(0, 0), along_z(0, 1), along_z(1, 0), along_z(1, 1)
    x0 = z00 + f[1] * (z01 - z00)
    x1 = z10 + f[1] * (z11 - z10)
    return x0 + f[0] * (x1 - x0)


def texture_weight(appearance: Appearance, coords: np.ndarray) -> np.ndarray:
    """Blend weight of ``texture_color`` (1) against ``color`` (0) at texture coordinates.

    Args:
        appearance: the surface's appearance.
        coords: (K, 3) texture coordinates (canonical for instances, metres for backgrounds).
    Returns:
        (K,) float32 in [0, 1]: 0/1 for stripes and checker, smooth for noise, 0 for plain.
    """
    q = np.asarray(coords, dtype=np.float32) * np.float32(appearance.texture_scale)
    if appearance.texture == "plain":
        return np.zeros(len(q), dtype=np.float32)
    if appearance.texture == "stripes":
        band = np.floor(2.0 * q[:, appearance.texture_axis]).astype(np.int64)
        return (band & 1).astype(np.float32)
    if appearance.texture == "checker":
        cells = np.floor(2.0 * q).astype(np.int64)
        return ((cells[:, 0] + cells[:, 1] + cells[:, 2]) & 1).astype(np.float32)
    return _value_noise(q, appearance.seed)


def _albedo(
    hits: _Hits,
    n_objects: int,
    appearances: Sequence[Appearance],
    background: Sequence[BackgroundSurface],
    coord: np.ndarray,
) -> np.ndarray:
    """(N, 3) float32 albedo of every pixel (garbage at misses).

    ``coord`` (N, 3) holds the canonical coordinates of the instance hits: instance textures are
    evaluated on them, background textures on the (texture-frame) hit points.
    """
    base = np.array([a.color for a in appearances] + [(0.0, 0.0, 0.0)], dtype=np.float32)
    albedo = np.take(base, hits.surface, axis=0)
    for k, app in enumerate(appearances):
        if app.texture == "plain":
            continue
        idx = hits.pixels(k)
        if not len(idx):
            continue
        if k < n_objects:
            tex = _take_rows(coord, idx)
        else:
            tex = background[k - n_objects].texture_coords(_take_rows(hits.points, idx))
        w = texture_weight(app, tex)
        step = np.asarray(app.texture_color, dtype=np.float32) - base[k]
        if app.texture in ("stripes", "checker"):  # weights 0 (albedo as is) or 1: one colour
            _put_rows(albedo, idx[w > 0], base[k] + np.float32(1.0) * step)
        else:
            _put_rows(albedo, idx, base[k] + w[:, None] * step)
    return albedo


# ------------------------------------------------------------------------------ shading
def _columns(a: np.ndarray, idx: np.ndarray) -> list[np.ndarray]:
    """Rows ``idx`` (K,) of an (N, 3) array as 3 contiguous (K,) columns (fast elementwise math)."""
    return [a[:, c].take(idx) for c in range(3)]


def _normalize(v: list[np.ndarray], floor: float = 0.0) -> None:
    """Scale 3 columns (K,) in place to unit length (lengths below ``floor`` count as it)."""
    length = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])  # the order of np.linalg.norm
    if floor > 0:
        np.maximum(length, floor, out=length)
    for c in v:
        c /= length


def _shade(
    hits: _Hits,
    albedo: np.ndarray,
    appearances: Sequence[Appearance],
    lighting: Lighting,
    shadow: Callable[[np.ndarray, np.ndarray], None] | None,
) -> np.ndarray:
    """(N, 3) float32 linear RGB: albedo (ambient + sum_i I_i max(0, n.l_i) V_i) + white specular.

    ``V_i`` is 1 where the shadow ray towards light ``i`` escapes the scene, and always 1 without
    ``shadow`` (which zeroes ``n.l_i`` (N,) in place where it does not, given the float32 light
    direction). Highlights are computed only on the lit pixels of surfaces with
    ``specular > 0``.
    """
    n, p = hits.normals, hits.points
    diffuse = np.full(len(p), lighting.ambient, dtype=np.float32)
    spec_of = np.array([a.specular for a in appearances] + [0.0], dtype=np.float32)
    shin_of = np.array([a.shininess for a in appearances] + [1.0], dtype=np.float32)
    shiny = np.flatnonzero(spec_of[hits.surface] > 0)
    specular = np.zeros(len(shiny), dtype=np.float32)
    if len(shiny):
        eye = [-c for c in _columns(p, shiny)]  # (K,) each: unit vectors towards the camera
        _normalize(eye)
        n_shiny = _columns(n, shiny)
        w_shiny, e_shiny = spec_of[hits.surface[shiny]], shin_of[hits.surface[shiny]]
    for direction, intensity in lighting.unit_lights():
        if intensity == 0:
            continue
        l32 = direction.astype(np.float32)
        ndl = n @ l32  # (N,), 0 at misses (zero normals)
        if shadow is not None:
            shadow(ndl, l32)
        diffuse += np.float32(intensity) * np.maximum(ndl, 0.0)
        if len(shiny):
            weight = np.float32(intensity) * w_shiny
            specular += _highlight(ndl[shiny], n_shiny, eye, l32, weight, e_shiny)
    rgb = albedo * diffuse[:, None]
    if len(shiny):
        _put_rows(rgb, shiny, _take_rows(rgb, shiny) + specular[:, None])
    return rgb


def _highlight(
    ndl: np.ndarray,
    normals: list[np.ndarray],
    eye: list[np.ndarray],
    light: np.ndarray,
    weight: np.ndarray,
    exponent: np.ndarray,
) -> np.ndarray:
    """(K,) float32 Blinn-Phong term ``weight * max(0, n.h)^exponent`` of one light (0 where
    ``ndl`` (K,) <= 0), from 3 columns (K,) of unit normals and unit eye vectors; ``weight``
    (K,) is the light's intensity times the specular weight."""
    out = np.zeros(len(ndl), dtype=np.float32)
    lit = np.flatnonzero(ndl > 0)
    if not len(lit):
        return out
    half = [e.take(lit) + light[c] for c, e in enumerate(eye)]
    _normalize(half, floor=1e-12)
    ndh = normals[0].take(lit) * half[0]
    ndh += normals[1].take(lit) * half[1]
    ndh += normals[2].take(lit) * half[2]
    np.maximum(ndh, 0.0, out=ndh)
    out[lit] = weight[lit] * ndh ** exponent[lit]
    return out


# ------------------------------------------------------------------------------ shadows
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


def _to_uint8(rgb: np.ndarray) -> np.ndarray:
    return np.clip(rgb * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8)


# ------------------------------------------------------------------------------ render
def _validate(
    objects: Sequence[RenderObject],
    intrinsics: Intrinsics,
    background: Sequence[BackgroundSurface],
    lighting: Lighting,
) -> None:
    if not isinstance(intrinsics, Intrinsics):
        raise ValueError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    seen: set[int] = set()
    for obj in objects:
        if not isinstance(obj, RenderObject):
            raise ValueError(f"objects must be RenderObject instances, got {type(obj).__name__}")
        obj.validate()
        if obj.inst_id in seen:
            raise ValueError(f"duplicate inst_id {obj.inst_id}: every object needs its own id")
        seen.add(obj.inst_id)
    for surf in background:
        if not isinstance(surf, BackgroundSurface):
            raise ValueError(
                f"background must hold BackgroundSurface instances, got {type(surf).__name__}"
            )
        surf.validate()
    if not isinstance(lighting, Lighting):
        raise ValueError(f"lighting must be a Lighting, got {type(lighting).__name__}")
    lighting.validate()


def _empty_buffers(h: int, w: int, background_color: Sequence[float]) -> RenderBuffers:
    color = np.empty((h, w, 3), dtype=np.uint8)
    color[:] = _to_uint8(np.asarray(background_color))
    return RenderBuffers(
        color=color,
        depth=np.zeros((h, w), dtype=np.float32),
        mask=np.full((h, w), BACKGROUND_ID, dtype=np.uint8),
        class_map=np.zeros((h, w), dtype=np.uint8),
        coord=np.full((h, w, 3), np.nan, dtype=np.float32),
        normals=np.zeros((h, w, 3), dtype=np.float32),
        hit_points=np.full((h, w, 3), np.nan, dtype=np.float32),
    )


def render_scene(
    objects: Sequence[RenderObject],
    intrinsics: Intrinsics,
    background: Sequence[BackgroundSurface] = (),
    lighting: Lighting | None = None,
) -> RenderBuffers:
    """Ray-cast one frame of posed instances and background surfaces (see the module docstring).

    Args:
        objects: the instances (may be empty), posed in the camera frame, distinct ``inst_id``.
        intrinsics: pinhole intrinsics; the image is ``intrinsics.height x intrinsics.width``.
        background: non-instance surfaces, already in the camera frame.
        lighting: lights and shadows; default :class:`Lighting()` (one key light, shadows on).
    Returns:
        :class:`RenderBuffers` with every buffer of shape (H, W[, 3]).
    Raises:
        RuntimeError: embree (``embreex``) is not available.
        ValueError: an invalid object, surface, lighting or duplicate ``inst_id``.
    """
    _require_embree()
    lighting = Lighting() if lighting is None else lighting
    objects, background = list(objects), list(background)
    _validate(objects, intrinsics, background, lighting)
    h, w = intrinsics.shape
    appearances = [o.appearance for o in objects] + [b.appearance for b in background]
    if not appearances:
        return _empty_buffers(h, w, lighting.background_color)

    geom = _assemble(objects, background)
    scenes = _build_scenes(geom, lighting.shadows)
    spheres = _bounding_spheres(geom)
    hits = _primary_hits(scenes, intrinsics, _object_footprint(geom, spheres, intrinsics))
    miss = np.flatnonzero(~hits.hit)

    coord = np.full((h * w, 3), np.nan, dtype=np.float32)
    for k, obj in enumerate(objects):
        idx = hits.pixels(k)
        local = (_take_rows(hits.points, idx) - obj.translation) @ obj.rotation / obj.scale
        _put_rows(coord, idx, local)
    albedo = _albedo(hits, len(objects), appearances, background, coord)
    shadow = None
    if lighting.shadows:
        origins = hits.points + np.float32(SHADOW_OFFSET) * hits.normals
        occluders = _occluders(geom, spheres)
        shadow = functools.partial(_shadow, origins=origins, scenes=scenes, occluders=occluders)
    color = _to_uint8(_shade(hits, albedo, appearances, lighting, shadow))
    color[miss] = _to_uint8(np.asarray(lighting.background_color))

    # Lookup tables over surfaces, the last entry standing for misses (surface -1).
    n_bg = len(background) + 1
    inst_of = np.array([o.inst_id for o in objects] + [BACKGROUND_ID] * n_bg, dtype=np.uint8)
    class_of = np.array([o.class_id for o in objects] + [0] * n_bg, dtype=np.uint8)
    points = hits.points
    points[miss] = np.nan
    return RenderBuffers(
        color=color.reshape(h, w, 3),
        depth=hits.depth.reshape(h, w),
        mask=inst_of[hits.surface].reshape(h, w),
        class_map=class_of[hits.surface].reshape(h, w),
        coord=coord.reshape(h, w, 3),
        normals=hits.normals.reshape(h, w, 3),
        hit_points=points.reshape(h, w, 3),
    )
