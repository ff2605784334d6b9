"""Pictures of a prediction: a 2D overlay on the image (PNG) and a 3D scene (GLB).

* :func:`draw_overlay`: each object's projected 3D box (``scale * size``, R, t), its axes
  (x red, y green, z blue, half the box), a ``class score`` label, and its top grasps as
  gripper outlines (:func:`~scenegrasp.vis.render.gripper_skeleton` placed by each grasp pose,
  projected with K) coloured by their predicted success (red 0 through green 1, so a
  low-confidence best grasp reads as such); segments behind the camera are skipped. :func:`write_png` writes it.
* :func:`build_scene` / :func:`write_glb`: a ``trimesh.Scene`` of the observed point cloud
  (back-projected depth, subsampled, its RGB colours), each object's decoded points coloured by
  their predicted grasp success (:func:`~scenegrasp.vis.render.grasp_score_colors`: red 0
  through green 1) and its top grasps as gripper skeletons (``Path3D`` line segments, which trimesh
  exports to GLB as line primitives). All in the camera frame (x right, y down, z forward).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import trimesh

from scenegrasp.geometry.camera import backproject
from scenegrasp.gripper import transform_points
from scenegrasp.inference.predictor import InferenceObject, check_intrinsics
from scenegrasp.utils.io import atomic_path, write_bytes_atomic
from scenegrasp.vis.render import grasp_score_colors, gripper_skeleton

__all__ = ["box_corners", "build_scene", "draw_overlay", "project", "write_glb", "write_png"]

#: RGB colour per NOCS class id (0 unused).
CLASS_COLORS: dict[int, tuple[int, int, int]] = {
    1: (230, 159, 0), 2: (86, 180, 233), 3: (0, 158, 115), 4: (240, 228, 66),
    5: (0, 114, 178), 6: (204, 121, 167),
}  # fmt: skip
AXIS_COLORS = ((255, 0, 0), (0, 200, 0), (0, 0, 255))
#: The 12 edges of a box, as index pairs into :func:`box_corners`.
BOX_EDGES = (
    (0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7),
)  # fmt: skip
_SHIFT = 4  # sub-pixel bits for cv2 drawing


def project(K: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) K, (N, 3) camera points -> (N, 2) pixels (u, v) and (N,) depths z."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (p @ K.T)[:, :2] / z[:, None]
    return uv, z


def box_corners(obj: InferenceObject) -> np.ndarray:
    """(8, 3) camera-frame corners of the object's box ``scale * size`` about its origin."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    local = signs * (0.5 * obj.scale * np.asarray(obj.size))
    return local @ obj.rotation.T + obj.translation


def _line(img: np.ndarray, p0: np.ndarray, p1: np.ndarray, color: tuple[int, int, int],
          thickness: int = 1) -> None:  # fmt: skip
    if not (np.isfinite(p0).all() and np.isfinite(p1).all()):
        return
    q0 = tuple(int(v) for v in np.clip(np.round(p0 * (1 << _SHIFT)), -1e7, 1e7))
    q1 = tuple(int(v) for v in np.clip(np.round(p1 * (1 << _SHIFT)), -1e7, 1e7))
    cv2.line(img, q0, q1, color, thickness, lineType=cv2.LINE_AA, shift=_SHIFT)


def _segments(img: np.ndarray, K: np.ndarray, segs: np.ndarray, color: tuple[int, int, int],
              thickness: int = 1) -> None:  # fmt: skip
    """Draw (S, 2, 3) camera-frame segments; those with an end behind the camera are skipped."""
    uv, z = project(K, segs.reshape(-1, 3))
    uv, z = uv.reshape(-1, 2, 2), z.reshape(-1, 2)
    for (p0, p1), (z0, z1) in zip(uv, z, strict=True):
        if z0 > 1e-6 and z1 > 1e-6:
            _line(img, p0, p1, color, thickness)


def draw_overlay(
    rgb: np.ndarray,
    K: np.ndarray,
    objects: Sequence[InferenceObject],
    top_grasps: int = 5,
) -> np.ndarray:
    """(H, W, 3) uint8 RGB image, (3, 3) K, objects -> (H, W, 3) uint8 RGB with the overlay."""
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    Kc = check_intrinsics(K)
    out = np.ascontiguousarray(img.copy())
    for obj in objects:
        color = CLASS_COLORS.get(obj.class_id, (255, 255, 255))
        corners = box_corners(obj)
        _segments(out, Kc, corners[np.array(BOX_EDGES)], color, 1)
        half = 0.5 * obj.scale * np.asarray(obj.size)
        for axis, axis_color in enumerate(AXIS_COLORS):
            end = obj.translation + obj.rotation[:, axis] * half[axis]
            _segments(out, Kc, np.stack([obj.translation, end])[None], axis_color, 1)
        g = min(int(top_grasps), len(obj.grasp_poses))
        if g > 0:
            seg = gripper_skeleton(obj.grasp_widths[:g].astype(np.float64))  # (g, 4, 2, 3)
            pts = transform_points(obj.grasp_poses[:g].astype(np.float64), seg.reshape(g, 8, 3))
            grasp_rgb = np.round(255 * grasp_score_colors(obj.grasp_scores[:g])).astype(int)
            # worst first, so the best grasp is drawn on top
            for k in reversed(range(g)):
                r, gr, b = (int(c) for c in grasp_rgb[k])
                _segments(out, Kc, pts[k].reshape(-1, 2, 3), (r, gr, b), 1)
        uv, z = project(Kc, corners)
        front = z > 1e-6
        if front.any() and np.isfinite(uv[front]).all():
            top = uv[front][np.argmin(uv[front][:, 1])]
            org = (int(np.clip(top[0], 0, out.shape[1] - 1)), int(np.clip(top[1] - 3, 10, 1e7)))
            cv2.putText(out, f"{obj.category} {obj.score:.2f}", org, cv2.FONT_HERSHEY_SIMPLEX,
                        0.35, color, 1, cv2.LINE_AA)  # fmt: skip
    return out


def write_png(path: str | os.PathLike[str], rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 RGB image as PNG, atomically."""
    ok, data = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb)[..., ::-1]))
    if not ok:
        raise ValueError(f"could not encode {path} as PNG")
    return write_bytes_atomic(path, data.tobytes())


def _observed_cloud(
    rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray, max_points: int
) -> trimesh.PointCloud | None:
    v, u = np.nonzero(depth_m > 0)
    if len(v) == 0:
        return None
    step = max(1, int(np.ceil(len(v) / max_points)))
    v, u = v[::step], u[::step]
    colors = np.concatenate([rgb[v, u], np.full((len(v), 1), 255, np.uint8)], axis=1)
    return trimesh.PointCloud(backproject(u, v, depth_m[v, u], K), colors=colors)


def build_scene(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    objects: Sequence[InferenceObject],
    *,
    top_grasps: int = 5,
    max_points: int = 20000,
) -> trimesh.Scene:
    """The 3D scene (module docstring): (H, W, 3) uint8 RGB, (H, W) depth in metres, (3, 3) K."""
    Kc = check_intrinsics(K)
    scene = trimesh.Scene()
    cloud = _observed_cloud(np.asarray(rgb), np.asarray(depth_m), Kc, max_points)
    if cloud is not None:
        scene.add_geometry(cloud, geom_name="observed")
    for i, obj in enumerate(objects):
        if len(obj.points):
            rgb01 = grasp_score_colors(obj.point_grasp_success)
            colors = np.concatenate(
                [np.round(rgb01 * 255).astype(np.uint8), np.full((len(rgb01), 1), 255, np.uint8)],
                axis=1,
            )
            scene.add_geometry(
                trimesh.PointCloud(obj.points.astype(np.float64), colors=colors),
                geom_name=f"object_{i}_{obj.category}",
            )
        g = min(int(top_grasps), len(obj.grasp_poses))
        if g > 0:
            seg = gripper_skeleton(obj.grasp_widths[:g].astype(np.float64))
            pts = transform_points(obj.grasp_poses[:g].astype(np.float64), seg.reshape(g, 8, 3))
            scene.add_geometry(trimesh.load_path(pts.reshape(-1, 2, 3)),
                               geom_name=f"object_{i}_grippers")  # fmt: skip
    return scene


def write_glb(path: str | os.PathLike[str], scene: trimesh.Scene) -> Path:
    """Export the scene as binary glTF (GLB), atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        data = scene.export(file_type="glb")
        tmp.write_bytes(data if isinstance(data, bytes) else bytes(data))
    return path
