"""Depth refinement: each detected object's decoded surface moved onto the observed depth.

The network reads an object's translation to 1-2 cm, but a grasp needs millimetres: the
contacts of a parallel-jaw grasp sit on the surface. The depth image shows the surface the
camera sees, so after decoding, the observed points near each object are registered onto the
object's decoded surface points by trimmed point-to-point ICP:

* the observed points: the depth image back-projected through ``K`` (every ``stride``-th pixel
  in u and v, readings > 0), those within ``max_distance`` of the decoded points as decoded
  (the candidates of every iteration);
* each iteration pairs every observed point with its nearest decoded point (a KD-tree on the
  decoded points) and keeps the pairs closer than a gate that shrinks linearly from
  ``max_distance`` to ``min_distance``: most points of the table and of neighbours are farther
  than the gate from the object's surface (the table right under it is not, and pulls it by
  about a millimetre), and the decoded points on the object's far side are rarely the nearest
  to a point the camera sees (they can be, on a wall or lid thinner than the gate);
* the update: the mean offset of the pairs (``mode="translation"``), or the rigid motion of
  :func:`trimesh.registration.procrustes` (``mode="rigid"``); the scale is never changed (one
  side of an object does not fix its size).

A refinement that finds fewer than ``min_points`` pairs, or moves the object more than
``max_translation`` (the centre of its decoded points' axis-aligned box) or turns it more than
``max_rotation_deg``, is not applied: the object keeps the network's pose. The motion moves everything in the camera frame together: points,
grasp poses and the pose itself (``R' = dR R``, ``t' = dR t + dt``), so
``points = t + R (scale points_canonical)`` still holds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree
from trimesh.registration import procrustes

from scenegrasp.config import ConfigError
from scenegrasp.geometry.camera import backproject
from scenegrasp.geometry.rotations import rotation_error_deg
from scenegrasp.predictions import Grasps
from scenegrasp.utils.fields import require_choice, require_numbers

if TYPE_CHECKING:
    from scenegrasp.inference.predictor import InferenceObject

__all__ = [
    "REFINE_MODES",
    "DepthRefineConfig",
    "observed_points",
    "refine_motion",
    "refine_objects",
]

REFINE_MODES = ("none", "translation", "rigid")


@dataclass(frozen=True)
class DepthRefineConfig:
    """Settings of :func:`refine_objects` (``scenegrasp predict refine.*``).

    Attributes:
        mode: ``"none"``, ``"translation"`` or ``"rigid"`` (see the module docstring).
        iterations: ICP iterations.
        max_distance, min_distance: the pairing gate (m) of the first and the last iteration.
        min_points: fewer pairs than this in any iteration: the object is left as it is.
        max_translation: (m) and ``max_rotation_deg``: a larger motion is not applied.
        stride: back-project every ``stride``-th pixel in u and v.
    """

    mode: str = "none"
    iterations: int = 10
    max_distance: float = 0.03
    min_distance: float = 0.01
    min_points: int = 30
    max_translation: float = 0.05
    max_rotation_deg: float = 20.0
    stride: int = 2

    def __post_init__(self) -> None:
        require_numbers(self, "refine", ("iterations", "min_points", "stride"), integer=True)
        lengths = ("max_distance", "min_distance", "max_translation", "max_rotation_deg")
        require_numbers(self, "refine", lengths)
        require_choice(self, "refine", "mode", REFINE_MODES)
        if self.iterations < 1 or self.min_points < 3 or self.stride < 1:
            raise ConfigError(
                "refine.iterations >= 1, refine.min_points >= 3 and refine.stride >= 1 are "
                f"required, got {self.iterations}, {self.min_points}, {self.stride}"
            )
        if not 0 < self.min_distance <= self.max_distance:
            raise ConfigError(
                "refine needs 0 < min_distance <= max_distance (m), got "
                f"{self.min_distance}, {self.max_distance}"
            )
        if not (self.max_translation > 0 and self.max_rotation_deg > 0):
            raise ConfigError("refine.max_translation and refine.max_rotation_deg must be > 0")


def observed_points(depth: np.ndarray, K: np.ndarray, stride: int = 1) -> np.ndarray:
    """(M, 3) camera-frame points (m) of the (H, W) depth (m, 0 = no reading) through (3, 3)
    ``K``, every ``stride``-th pixel in u and v."""
    v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[::stride, ::stride]
    keep = z > 0
    return backproject(u[keep], v[keep], z[keep], K)


def _gates(cfg: DepthRefineConfig) -> np.ndarray:
    return np.linspace(cfg.max_distance, cfg.min_distance, int(cfg.iterations))


def refine_motion(
    surface: np.ndarray, scene: np.ndarray, cfg: DepthRefineConfig
) -> np.ndarray | None:
    """The (4, 4) camera-frame motion that puts the decoded (N, 3) ``surface`` onto the observed
    (M, 3) ``scene`` points, or ``None`` (too few pairs, or a motion over the limits)."""
    if cfg.mode == "none" or len(surface) < 3:
        return None
    centre = 0.5 * (surface.min(axis=0) + surface.max(axis=0))
    radius = float(np.linalg.norm(surface - centre, axis=1).max()) + cfg.max_distance
    scene = scene[np.linalg.norm(scene - centre, axis=1) <= radius]
    if len(scene) < cfg.min_points:
        return None
    tree = cKDTree(surface)
    near, _ = tree.query(scene, distance_upper_bound=cfg.max_distance)
    scene = scene[np.isfinite(near)]  # the candidates: within the first gate of the decoded pose
    inverse = np.eye(4)  # maps the scene onto the decoded surface: the motion's inverse
    for gate in _gates(cfg):
        moved = scene @ inverse[:3, :3].T + inverse[:3, 3]
        dist, nearest = tree.query(moved, distance_upper_bound=gate)
        paired = np.isfinite(dist)
        if int(paired.sum()) < cfg.min_points:
            return None
        source, target = moved[paired], surface[nearest[paired]]
        step = np.eye(4)
        if cfg.mode == "translation":
            step[:3, 3] = (target - source).mean(axis=0)
        else:
            step = procrustes(source, target, reflection=False, scale=False, return_cost=False)
        inverse = step @ inverse
    motion = np.linalg.inv(inverse)
    turn = float(rotation_error_deg(motion[:3, :3], np.eye(3)))
    moved_by = np.linalg.norm(motion[:3, :3] @ centre + motion[:3, 3] - centre)
    if moved_by > cfg.max_translation or turn > cfg.max_rotation_deg:
        return None
    return motion


def _moved(obj: InferenceObject, motion: np.ndarray) -> InferenceObject:
    rot, shift = motion[:3, :3], motion[:3, 3]
    poses = obj.grasp_poses.astype(np.float64)
    return dataclasses.replace(
        obj,
        rotation=rot @ obj.rotation,
        translation=rot @ obj.translation + shift,
        points=(obj.points @ rot.T + shift).astype(obj.points.dtype),
        grasps=Grasps((motion @ poses).astype(np.float32), obj.grasp_widths, obj.grasp_scores),
    )


def refine_objects(
    objects: Sequence[InferenceObject], depth: np.ndarray, K: np.ndarray,
    cfg: DepthRefineConfig,
) -> list[InferenceObject]:  # fmt: skip
    """The objects (camera frame of ``depth``, (H, W) metres, and ``K``) with their surfaces
    moved onto the depth; an object without a motion (:func:`refine_motion`) is returned as it
    was."""
    if cfg.mode == "none" or not objects:
        return list(objects)
    scene = observed_points(depth, np.asarray(K, np.float64), int(cfg.stride))
    out = []
    for obj in objects:
        motion = refine_motion(obj.points.astype(np.float64), scene, cfg)
        out.append(obj if motion is None else _moved(obj, motion))
    return out
