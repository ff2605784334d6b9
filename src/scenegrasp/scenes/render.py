"""CPU ray-cast renderer of a posed multi-object scene: colour, depth, mask, classes, NOCS map.

One frame is rendered by casting one primary ray per pixel into a single embree BVH built over
every mesh of the frame (instances and background surfaces concatenated, in the camera frame),
then shading the hits with ambient + Lambert (+ optional Blinn-Phong) light from directional
lights, with one batched shadow query per light. Shadow rays that provably escape (outside every
object's bounding-sphere cylinder and above a supporting plane of every background surface) are
culled first, which leaves roughly a quarter of a table-top frame's rays to embree.

embree is driven through ``embreex`` directly (the package trimesh's ray module wraps): one call
returns the hit face, the ray parameter and the geometric normal of every pixel, and occlusion
queries stop at the first blocker. ``trimesh.ray.has_embree`` decides whether it is available.

Conventions (shared with :mod:`scenegrasp.nocs.frame` and :mod:`scenegrasp.vis.camera`):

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

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from scenegrasp.nocs.frame import BACKGROUND_ID
from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.vis.camera import Intrinsics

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


class _SceneBVH:
    """One embree scene over a triangle soup: first hits and occlusion queries (float32)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene

        # Robust (watertight) traversal: no rays slip through the edges shared by two triangles.
        self._scene = EmbreeScene(robust=True)
        TriangleMesh(
            self._scene,
            np.ascontiguousarray(vertices, dtype=np.float32),
            np.ascontiguousarray(faces, dtype=np.int32),
        )

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
        """(N, 3) float32 rays -> dict of (N,) ``primID`` int32 (-1 = miss), ``tfar`` float32 (ray
        parameter of the hit), ``u, v`` float32 barycentrics and (N, 3) ``Ng`` float32 geometric
        (unnormalised) normals."""
        return self._scene.run(origins, directions, output=1)

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N, 3) float32 rays -> (N,) bool, something lies along the (infinite) ray."""
        return self._scene.run(origins, directions, query="OCCLUDED") != -1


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
    vertices: np.ndarray  # (V, 3) float64, camera frame
    faces: np.ndarray  # (F, 3) int64 into vertices
    face_surface: np.ndarray  # (F + 1,) int64 surface of each face (objects first), then -1
    vertex_offsets: np.ndarray  # (S + 1,) surface k owns vertices [offsets[k], offsets[k + 1])
    face_offsets: np.ndarray  # (S + 1,) surface k owns faces [offsets[k], offsets[k + 1])


def _assemble(
    objects: Sequence[RenderObject], background: Sequence[BackgroundSurface]
) -> _Geometry:
    """Concatenate every surface's camera-frame triangles, remembering each face's surface."""
    verts = [o.camera_vertices() for o in objects]
    verts += [np.asarray(b.mesh.vertices, dtype=np.float64) for b in background]
    faces = [np.asarray(o.mesh.faces) for o in objects]
    faces += [np.asarray(b.mesh.faces) for b in background]
    vertex_offsets = np.cumsum([0] + [len(v) for v in verts])
    counts = [len(f) for f in faces]
    return _Geometry(
        vertices=np.concatenate(verts),
        faces=np.concatenate([f + o for f, o in zip(faces, vertex_offsets)]).astype(np.int64),
        face_surface=np.append(np.repeat(np.arange(len(faces)), counts), -1),
        vertex_offsets=vertex_offsets,
        face_offsets=np.cumsum([0, *counts]),
    )


@dataclass
class _Hits:
    """The primary rays' hits, dense over the ``N = H * W`` pixels (row-major)."""

    hit: np.ndarray  # (N,) bool, the ray hit a surface
    surface: np.ndarray  # (N,) int64 surface index (objects first, then backgrounds), -1 = miss
    depth: np.ndarray  # (N,) float32 z-depth, 0 = miss
    points: np.ndarray  # (N, 3) float32 camera-frame hit points, 0 at misses
    normals: np.ndarray  # (N, 3) float32 unit face normals facing the camera, 0 at misses


def _primary_hits(bvh: _SceneBVH, geom: _Geometry, intrinsics: Intrinsics) -> _Hits:
    origins, directions = _pixel_rays(intrinsics)
    res = bvh.first_hits(origins, directions)
    prim = res["primID"]
    hit = prim >= 0
    # Directions have z = 1, so the ray parameter is the z-depth.
    depth = np.where(hit, res["tfar"], np.float32(0.0))
    points = directions * depth[:, None]
    surface = geom.face_surface[prim]  # its last entry is -1: primID -1 (a miss) reads it
    n = res["Ng"]
    norm2 = np.einsum("ij,ij->i", n, n)
    # One scale per ray: normalise and turn against the view ray (the camera is the origin).
    facing = np.einsum("ij,ij->i", n, directions)
    k = np.where(norm2 > 0, 1.0 / np.sqrt(np.maximum(norm2, 1e-30)), 0.0).astype(np.float32)
    k[facing > 0] *= -1.0
    return _Hits(hit=hit, surface=surface, depth=depth, points=points, normals=n * k[:, None])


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
        idx = np.flatnonzero(hits.surface == k)
        if not len(idx):
            continue
        if k < n_objects:
            tex = _take_rows(coord, idx)
        else:
            tex = background[k - n_objects].texture_coords(_take_rows(hits.points, idx))
        w = texture_weight(app, tex)[:, None]
        second = np.asarray(app.texture_color, dtype=np.float32)
        _put_rows(albedo, idx, base[k] + w * (second - base[k]))
    return albedo


# ------------------------------------------------------------------------------ shading
def _shade(
    hits: _Hits,
    albedo: np.ndarray,
    appearances: Sequence[Appearance],
    lighting: Lighting,
    bvh: _SceneBVH,
    occluders: _Occluders | None,
) -> np.ndarray:
    """(N, 3) float32 linear RGB: albedo (ambient + sum_i I_i max(0, n.l_i) V_i) + white specular.

    ``V_i`` is 1 where the shadow ray towards light ``i`` escapes the scene (always 1 without
    shadows). Highlights are computed only on the pixels of surfaces with ``specular > 0``.
    """
    n, p = hits.normals, hits.points
    diffuse = np.full(len(p), lighting.ambient, dtype=np.float32)
    spec_of = np.array([a.specular for a in appearances] + [0.0], dtype=np.float32)
    shin_of = np.array([a.shininess for a in appearances] + [1.0], dtype=np.float32)
    shiny = np.flatnonzero(spec_of[hits.surface] > 0)
    specular = np.zeros(len(shiny), dtype=np.float32)
    if len(shiny):
        eye = -_take_rows(p, shiny)
        eye /= np.linalg.norm(eye, axis=1, keepdims=True)
        n_shiny, w_shiny = _take_rows(n, shiny), spec_of[hits.surface[shiny]]
        e_shiny = shin_of[hits.surface[shiny]]
    for direction, intensity in lighting.unit_lights():
        if intensity == 0:
            continue
        l32 = direction.astype(np.float32)
        ndl = n @ l32  # (N,), 0 at misses (zero normals)
        if occluders is not None:
            _shadow(ndl, p, n, l32, bvh, occluders)
        diffuse += np.float32(intensity) * np.maximum(ndl, 0.0)
        if len(shiny):
            half = eye + l32
            half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-12)
            ndh = np.clip(np.einsum("ij,ij->i", n_shiny, half), 0.0, None)
            visible = ndl[shiny] > 0
            specular += np.float32(intensity) * w_shiny * np.where(visible, ndh**e_shiny, 0.0)
    rgb = albedo * diffuse[:, None]
    if len(shiny):
        _put_rows(rgb, shiny, _take_rows(rgb, shiny) + specular[:, None])
    return rgb


# ------------------------------------------------------------------------------ shadows
# Most shadow rays of a table-top frame start on the table and escape: casting them all costs as
# much as the primary rays. Rays that provably cannot be blocked are skipped, conservatively:
# an object can only block a ray that passes through its bounding sphere, and a background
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


def _occluders(geom: _Geometry, n_objects: int) -> _Occluders:
    """Bounding spheres of the objects and supporting planes of the background surfaces."""
    centers, radii, planes = [], [], []
    for k in range(len(geom.vertex_offsets) - 1):
        v = geom.vertices[geom.vertex_offsets[k] : geom.vertex_offsets[k + 1]]
        if k < n_objects:
            c = (v.min(axis=0) + v.max(axis=0)) / 2.0
            centers.append(c)
            radii.append(float(np.sqrt(((v - c) ** 2).sum(axis=1).max())))
        else:
            faces = geom.faces[geom.face_offsets[k] : geom.face_offsets[k + 1]]
            planes.append(_supporting_planes(v, faces - geom.vertex_offsets[k]))
    return _Occluders(
        centers=np.asarray(centers, dtype=np.float64).reshape(-1, 3),
        radii=np.asarray(radii, dtype=np.float64),
        planes=planes,
    )


def _light_basis(light: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal vectors perpendicular to the unit ``light`` (3,)."""
    helper = np.eye(3)[int(np.argmin(np.abs(light)))]
    a = np.cross(light, helper)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(light, a)])


def _near_spheres(
    origins: np.ndarray, light: np.ndarray, centers: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """(N,) bool: the line through each origin (N, 3) along ``light`` may cross a sphere.

    Lines and discs are projected onto the plane perpendicular to the light; the discs are
    rasterised conservatively into a coarse grid that the projected origins look up.
    """
    out = np.zeros(len(origins), dtype=bool)
    if not len(radii):
        return out
    basis = _light_basis(light)
    disc = centers @ basis.T  # (M, 2)
    lo = (disc - radii[:, None]).min(axis=0)
    hi = (disc + radii[:, None]).max(axis=0)
    cell = max(float((hi - lo).max()) / _CULL_GRID, 1e-6)
    shape = np.ceil((hi - lo) / cell).astype(np.int64) + 1
    grid = np.zeros(shape, dtype=bool)
    for c, r in zip(disc, radii + 0.01 * cell + 1e-5):  # margin: float32 lookups below
        i0 = np.maximum(np.floor((c - r - lo) / cell).astype(np.int64), 0)
        i1 = np.minimum(np.floor((c + r - lo) / cell).astype(np.int64) + 1, shape)
        ia, ib = np.arange(i0[0], i1[0]), np.arange(i0[1], i1[1])
        # distance from the disc centre to the nearest point of each cell
        da = np.clip(c[0], lo[0] + ia * cell, lo[0] + (ia + 1) * cell) - c[0]
        db = np.clip(c[1], lo[1] + ib * cell, lo[1] + (ib + 1) * cell) - c[1]
        grid[np.ix_(ia, ib)] |= da[:, None] ** 2 + db[None, :] ** 2 <= r * r
    ab = basis.astype(np.float32) @ origins.T  # (2, N)
    ia = np.floor((ab[0] - np.float32(lo[0])) / np.float32(cell))
    ib = np.floor((ab[1] - np.float32(lo[1])) / np.float32(cell))
    inside = (ia >= 0) & (ia < shape[0]) & (ib >= 0) & (ib < shape[1])
    flat = np.clip(ia, 0, shape[0] - 1).astype(np.intp) * shape[1]
    flat += np.clip(ib, 0, shape[1] - 1).astype(np.intp)
    return inside & grid.reshape(-1)[flat]


def _may_be_blocked(origins: np.ndarray, light: np.ndarray, occ: _Occluders) -> np.ndarray:
    """(N,) bool: the shadow ray from each origin (N, 3) towards ``light`` (3,) may be blocked.

    False only where it provably is not (see the comment above :data:`_CULL_GRID`).
    """
    out = _near_spheres(origins, light, occ.centers, occ.radii)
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
            out[:] = True
            return out
        heights = origins @ normals[best].T.astype(np.float32)  # (N, P)
        limits = limits[best].astype(np.float32)
        separated = heights[:, 0] > limits[0]
        for j in range(1, len(best)):
            separated |= heights[:, j] > limits[j]
        out |= ~separated
    return out


def _shadow(
    ndl: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    light: np.ndarray,
    bvh: _SceneBVH,
    occluders: _Occluders,
) -> None:
    """Zero ``ndl`` (N,) in place where the lit pixel's shadow ray towards ``light`` is blocked.

    Rays start at ``points + SHADOW_OFFSET * normals`` (N, 3); those that cannot be blocked are
    culled, the rest go to embree in one batched occlusion query.
    """
    lit = ndl > 0
    if not lit.any():
        return
    origins = points + np.float32(SHADOW_OFFSET) * normals
    cast = np.flatnonzero(lit & _may_be_blocked(origins, light.astype(np.float64), occluders))
    if not len(cast):
        return
    if len(cast) > 0.7 * len(ndl):  # cheaper to cast every ray than to gather these
        blocked = bvh.occluded(origins, np.broadcast_to(light, origins.shape).copy())
        ndl[lit & blocked] = 0.0
        return
    rays = _take_rows(origins, cast)
    ndl[cast[bvh.occluded(rays, np.broadcast_to(light, rays.shape).copy())]] = 0.0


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
    bvh = _SceneBVH(geom.vertices, geom.faces)
    hits = _primary_hits(bvh, geom, intrinsics)
    miss = np.flatnonzero(~hits.hit)

    coord = np.full((h * w, 3), np.nan, dtype=np.float32)
    for k, obj in enumerate(objects):
        idx = np.flatnonzero(hits.surface == k)
        local = (_take_rows(hits.points, idx) - obj.translation) @ obj.rotation / obj.scale
        _put_rows(coord, idx, local)
    albedo = _albedo(hits, len(objects), appearances, background, coord)
    occluders = _occluders(geom, len(objects)) if lighting.shadows else None
    color = _to_uint8(_shade(hits, albedo, appearances, lighting, bvh, occluders))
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
