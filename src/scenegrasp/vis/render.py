"""Ray-cast rendering of one mesh, with optional per-point colours and grippers.

No OpenGL: one ray per pixel centre is cast through the project's embree core
(:class:`~scenegrasp.geometry.embree_bvh.EmbreeBVH`, as in the scene renderer), each hit is
shaded flat from its face normal with ambient + Lambert light from a key light fixed to the
camera ("headlight", slightly above and left of the eye). Faces are lit two-sided, so open
meshes and inward-facing triangles still render.

Colours are RGB. Wherever a colour is accepted, floats are read as [0, 1] and integer arrays or
tuples of ints as [0, 255]. Images are (H, W, 3) uint8 RGB (convert with ``[..., ::-1]`` before
``cv2.imwrite``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from scenegrasp.geometry.camera import Camera, Intrinsics, look_at_pose
from scenegrasp.geometry.embree_bvh import EmbreeBVH
from scenegrasp.gripper import PandaGripper, transform_points

ColorLike = Sequence[float] | Sequence[int] | np.ndarray

DEFAULT_MESH_COLOR = (0.78, 0.78, 0.80)
DEFAULT_BACKGROUND = (255, 255, 255)
# Key light direction in the camera frame (x right, y down, z forward), pointing from the surface
# towards the light: behind the eye, a little up and to the left.
DEFAULT_LIGHT_DIR = (-0.35, -0.45, -1.0)
GRASP_SUCCESS_COLOR = (0.20, 0.72, 0.30)  # green
GRASP_FAIL_COLOR = (0.86, 0.24, 0.20)  # red


def as_rgb01(color: ColorLike, name: str = "color") -> np.ndarray:
    """A colour or (..., 3) colour array -> float64 in [0, 1] (integers are read as 0-255)."""
    c = np.asarray(color)
    if c.shape[-1:] != (3,):
        raise ValueError(f"{name} must be RGB with a last axis of 3, got shape {c.shape}")
    if np.issubdtype(c.dtype, np.integer):
        c = c.astype(np.float64) / 255.0
    else:
        c = c.astype(np.float64)
    if not np.all(np.isfinite(c)) or c.min(initial=0.0) < 0.0 or c.max(initial=0.0) > 1.0:
        raise ValueError(f"{name} must lie in [0, 1] (floats) or [0, 255] (integers)")
    return c


def _as_uint8_rgb(color: ColorLike, name: str) -> np.ndarray:
    return np.round(as_rgb01(color, name) * 255.0).astype(np.uint8)


@dataclass
class RenderResult:
    """What one render produces. ``H, W`` are the camera's image size."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) float64 z-depth along the optical axis; 0 where no hit
    mask: np.ndarray  # (H, W) bool, a ray hit the mesh
    face_index: np.ndarray  # (H, W) int64, index of the hit face; -1 where no hit
    camera: Camera


def auto_camera(
    mesh: trimesh.Trimesh,
    azimuth_deg: float = 35.0,
    elevation_deg: float = 25.0,
    image_size: int | tuple[int, int] = 160,
    fov_deg: float = 30.0,
    margin: float = 1.05,
    up: Sequence[float] = (0.0, 1.0, 0.0),
) -> Camera:
    """A camera that frames the mesh's bounding sphere from the given direction.

    The sphere is centred on the bounding-box centre with radius the farthest vertex; the camera
    sits far enough that the sphere's silhouette cone (times ``margin``) fits the smaller image
    side. Angles follow :func:`scenegrasp.geometry.camera.orbit_camera` (y-up: azimuth 0 looks along
    ``-z``).
    """
    center, radius = _bounding_sphere(mesh)
    intr = Intrinsics.from_fov(image_size, fov_deg)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    offset = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    dist = _framing_distance(radius, fov_deg, margin)
    return Camera(intr, look_at_pose(center + dist * offset, center, np.asarray(up, float)))


def camera_from_view_dir(
    mesh: trimesh.Trimesh,
    view_dir: Sequence[float],
    image_size: int | tuple[int, int] = 160,
    fov_deg: float = 30.0,
    margin: float = 1.05,
    up: Sequence[float] = (0.0, 1.0, 0.0),
) -> Camera:
    """Like :func:`auto_camera`, but the camera looks along ``view_dir`` (eye -> object centre)."""
    d = np.asarray(view_dir, dtype=np.float64).reshape(3)
    n = np.linalg.norm(d)
    if n < 1e-12:
        raise ValueError("view_dir has zero length")
    center, radius = _bounding_sphere(mesh)
    dist = _framing_distance(radius, fov_deg, margin)
    intr = Intrinsics.from_fov(image_size, fov_deg)
    return Camera(intr, look_at_pose(center - dist * d / n, center, np.asarray(up, float)))


def _bounding_sphere(mesh: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    if len(mesh.vertices) == 0:
        raise ValueError("cannot frame an empty mesh")
    lo, hi = mesh.bounds
    center = (lo + hi) / 2.0
    radius = float(np.max(np.linalg.norm(mesh.vertices - center, axis=1)))
    if not radius > 0:
        raise ValueError("mesh is degenerate (all vertices coincide)")
    return center, radius


def _framing_distance(radius: float, fov_deg: float, margin: float) -> float:
    if not margin >= 1.0:
        raise ValueError(f"margin must be >= 1, got {margin}")
    return margin * radius / np.sin(np.radians(fov_deg) / 2.0)


def _first_hits(
    mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(faces, rays, locations)`` of every ray that hits ``mesh``: (K,) face ids, (K,) ray ids
    and (K, 3) hit points, through the project's embree core (trimesh's pure-Python caster, with
    a warning, where embree is missing)."""
    if trimesh.ray.has_embree:
        hits = EmbreeBVH([(mesh.vertices, mesh.faces)]).first_hits(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
        )
        rays = np.flatnonzero(hits["primID"] >= 0)
        faces = hits["primID"][rays].astype(np.int64)
        t_hit = hits["tfar"][rays].astype(np.float64)
        return faces, rays, origins[rays] + t_hit[:, None] * directions[rays]
    warnings.warn(
        "embreex is not available; falling back to trimesh's slow pure-Python ray caster",
        RuntimeWarning,
        stacklevel=3,
    )
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    tri, ray_idx, loc = caster.intersects_id(
        origins, directions, multiple_hits=False, return_locations=True
    )
    return (np.asarray(tri, dtype=np.int64), np.asarray(ray_idx, dtype=np.int64),
            np.asarray(loc, dtype=np.float64).reshape(-1, 3))  # fmt: skip


def render_mesh_buffers(
    mesh: trimesh.Trimesh,
    camera: Camera | None = None,
    *,
    view_dir: Sequence[float] | None = None,
    image_size: int | tuple[int, int] = 160,
    fov_deg: float = 30.0,
    color: ColorLike = DEFAULT_MESH_COLOR,
    vertex_colors: np.ndarray | None = None,
    point_colors: tuple[np.ndarray, np.ndarray] | None = None,
    max_point_distance: float | None = None,
    background: ColorLike = DEFAULT_BACKGROUND,
    ambient: float = 0.35,
    diffuse: float = 0.65,
    light_dir: Sequence[float] = DEFAULT_LIGHT_DIR,
) -> RenderResult:
    """Ray-cast ``mesh`` and return the shaded image with its depth, hit mask and face ids.

    Args:
        mesh: the triangle mesh, in world coordinates.
        camera: the camera; if None one is made with :func:`camera_from_view_dir` when
            ``view_dir`` is given, else :func:`auto_camera` with its default angles, of
            ``image_size`` and ``fov_deg``.
        color: surface albedo where no other colour applies.
        vertex_colors: (V, 3) per-vertex albedo, interpolated barycentrically over each face.
        point_colors: ``(points (M, 3), colors (M, 3))``: each hit takes the colour of its nearest
            point (cKDTree), e.g. grasp-success colours of labelled surface points. Overrides
            ``vertex_colors``.
        max_point_distance: with ``point_colors``, hits farther than this (world units) from
            every point keep the base colour; None colours every hit.
        background: colour of pixels whose ray misses.
        ambient, diffuse: shading weights; intensity = ambient + diffuse * max(0, n . l).
        light_dir: (3,) direction towards the key light in the *camera* frame.
    Returns:
        :class:`RenderResult`.
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise ValueError("mesh has no faces")
    if camera is None:
        if view_dir is not None:
            camera = camera_from_view_dir(mesh, view_dir, image_size, fov_deg)
        else:
            camera = auto_camera(mesh, image_size=image_size, fov_deg=fov_deg)
    if ambient < 0 or diffuse < 0:
        raise ValueError(f"ambient and diffuse must be >= 0, got {ambient}, {diffuse}")
    base = as_rgb01(color, "color")
    bg = _as_uint8_rgb(background, "background")

    h, w = camera.intrinsics.shape
    origins, directions = camera.rays()
    tri, ray_idx, loc = _first_hits(mesh, origins, directions)

    image = np.empty((h * w, 3), dtype=np.uint8)
    image[:] = bg
    depth = np.zeros(h * w)
    face_index = np.full(h * w, -1, dtype=np.int64)
    if len(tri):
        d = directions[ray_idx]
        normals = np.asarray(mesh.face_normals, dtype=np.float64)[tri]
        # Two-sided lighting: turn every normal towards the viewer.
        normals *= np.where(np.sum(normals * d, axis=1) > 0, -1.0, 1.0)[:, None]
        light = camera.rotation @ np.asarray(light_dir, dtype=np.float64).reshape(3)
        ln = np.linalg.norm(light)
        if ln < 1e-12:
            raise ValueError("light_dir has zero length")
        light /= ln
        intensity = ambient + diffuse * np.clip(normals @ light, 0.0, None)

        albedo = np.broadcast_to(base, (len(tri), 3)).copy()
        if point_colors is not None:
            albedo = _nearest_point_albedo(loc, point_colors, albedo, max_point_distance)
        elif vertex_colors is not None:
            albedo = _interpolate_vertex_colors(mesh, vertex_colors, tri, loc)
        shaded = np.clip(albedo * intensity[:, None], 0.0, 1.0)
        image[ray_idx] = np.round(shaded * 255.0).astype(np.uint8)
        depth[ray_idx] = (loc - camera.position) @ camera.forward
        face_index[ray_idx] = tri
    mask = face_index >= 0
    return RenderResult(
        image=image.reshape(h, w, 3),
        depth=depth.reshape(h, w),
        mask=mask.reshape(h, w),
        face_index=face_index.reshape(h, w),
        camera=camera,
    )


def render_mesh(
    mesh: trimesh.Trimesh,
    camera: Camera | None = None,
    **kwargs,
) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of ``mesh``; see :func:`render_mesh_buffers` for the arguments."""
    return render_mesh_buffers(mesh, camera, **kwargs).image


def _nearest_point_albedo(
    hits: np.ndarray,
    point_colors: tuple[np.ndarray, np.ndarray],
    albedo: np.ndarray,
    max_distance: float | None,
) -> np.ndarray:
    """(K, 3) hit points -> (K, 3) albedo from the nearest coloured point."""
    try:
        points, colors = point_colors
    except (TypeError, ValueError) as exc:
        raise ValueError("point_colors must be a pair (points (M, 3), colors (M, 3))") from exc
    points = np.asarray(points, dtype=np.float64)
    colors = as_rgb01(colors, "point colors")
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"point_colors points must have shape (M>0, 3), got {points.shape}")
    if colors.shape != points.shape:
        raise ValueError(
            f"point_colors colors must have shape {points.shape} like the points, got {colors.shape}"
        )
    dist, idx = cKDTree(points).query(hits, k=1)
    out = albedo.copy()
    use = np.ones(len(hits), bool) if max_distance is None else dist <= max_distance
    out[use] = colors[idx[use]]
    return out


def _interpolate_vertex_colors(
    mesh: trimesh.Trimesh, vertex_colors: np.ndarray, tri: np.ndarray, hits: np.ndarray
) -> np.ndarray:
    vc = as_rgb01(vertex_colors, "vertex_colors")
    if vc.shape != (len(mesh.vertices), 3):
        raise ValueError(f"vertex_colors must have shape ({len(mesh.vertices)}, 3), got {vc.shape}")
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], hits)
    bary = np.clip(bary, 0.0, 1.0)
    bary /= np.maximum(bary.sum(axis=1, keepdims=True), 1e-12)
    return np.einsum("kj,kjc->kc", bary, vc[mesh.faces[tri]])


# ---------------------------------------------------------------------------- grippers
def gripper_skeleton(width: np.ndarray | float, gripper: PandaGripper | None = None) -> np.ndarray:
    """Line segments of a gripper outline in the grasp frame (metres).

    Segments: base -> palm centre (at ``finger_mount_z``), the palm bar across the finger roots,
    and the two fingers from their roots to the fingertips, at ``x = -+ width / 2``.

    Args:
        width: (*B,) or scalar opening in metres.
    Returns:
        (*B, 4, 2, 3) segment end points.
    """
    gripper = gripper or PandaGripper()
    hw = np.asarray(width, dtype=np.float64) / 2.0
    seg = np.zeros((*hw.shape, 4, 2, 3))
    zm, zt = gripper.finger_mount_z, gripper.fingertip_z
    seg[..., 0, 1, 2] = zm  # base (origin) -> palm centre
    seg[..., 1, 0, 0], seg[..., 1, 1, 0] = -hw, hw  # palm bar
    seg[..., 1, :, 2] = zm
    for k, sign in ((2, -1.0), (3, 1.0)):  # fingers
        seg[..., k, :, 0] = (sign * hw)[..., None]
        seg[..., k, 0, 2], seg[..., k, 1, 2] = zm, zt
    return seg


def draw_grippers(
    image: np.ndarray,
    camera: Camera,
    grasp_poses: np.ndarray,
    widths: np.ndarray | float,
    color: ColorLike = (255, 190, 0),
    *,
    scale: float = 1.0,
    thickness: int = 1,
    gripper: PandaGripper | None = None,
) -> np.ndarray:
    """Draw gripper outlines (:func:`gripper_skeleton`) onto a copy of a rendered image.

    Args:
        image: (H, W, 3) uint8 RGB image of ``camera``.
        grasp_poses: (G, 4, 4) metric grasp poses in the mesh frame
            (:func:`scenegrasp.gripper.grasp_pose`).
        widths: (G,) or scalar opening in metres.
        color: line colour.
        scale: metres per mesh unit; the metric gripper is divided by it. For a canonical (unit
            diagonal) mesh and labels of scale ``s``, pass poses built from ``s * points`` and
            ``scale=s``.
        thickness: line thickness in pixels.
        gripper: the hand's dimensions (default :class:`PandaGripper`).
    Returns:
        (H, W, 3) uint8 image with the grippers drawn on top (no occlusion test).
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    if img.shape[:2] != camera.intrinsics.shape:
        raise ValueError(
            f"image shape {img.shape[:2]} does not match the camera's {camera.intrinsics.shape}"
        )
    poses = np.asarray(grasp_poses, dtype=np.float64).reshape(-1, 4, 4)
    w = np.broadcast_to(np.asarray(widths, dtype=np.float64), (len(poses),))
    if not scale > 0:
        raise ValueError(f"scale must be positive, got {scale}")
    out = np.ascontiguousarray(img.copy())
    if len(poses) == 0:
        return out
    seg = gripper_skeleton(w, gripper).reshape(len(poses), 8, 3)
    pts = transform_points(poses, seg) / scale  # (G, 8, 3) mesh frame
    uv, z = camera.project(pts.reshape(-1, 3))
    uv, z = uv.reshape(-1, 2, 2), z.reshape(-1, 2)
    c = tuple(int(x) for x in _as_uint8_rgb(color, "color"))
    shift = 4  # sub-pixel precision for cv2.line
    for (p0, p1), (z0, z1) in zip(uv, z):
        if z0 <= 0 or z1 <= 0 or not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
            continue
        q0 = tuple(int(v) for v in np.clip(np.round(p0 * (1 << shift)), -1e7, 1e7))
        q1 = tuple(int(v) for v in np.clip(np.round(p1 * (1 << shift)), -1e7, 1e7))
        cv2.line(out, q0, q1, c, thickness, lineType=cv2.LINE_AA, shift=shift)
    return out


def grasp_score_colors(score: np.ndarray) -> np.ndarray:
    """(N,) predicted success in [0, 1] -> (N, 3) float colours, red at 0 through green at 1."""
    t = np.clip(np.nan_to_num(np.asarray(score, dtype=np.float64)), 0.0, 1.0)[:, None]
    return (1.0 - t) * np.asarray(GRASP_FAIL_COLOR) + t * np.asarray(GRASP_SUCCESS_COLOR)


def grasp_success_colors(success: np.ndarray) -> np.ndarray:
    """(N,) bool -> (N, 3) float colours: green where a grasp succeeds, red elsewhere."""
    s = np.asarray(success, dtype=bool)
    return np.where(s[:, None], np.asarray(GRASP_SUCCESS_COLOR), np.asarray(GRASP_FAIL_COLOR))
