"""Grasps checked against the observed depth: drop those whose hand would hit what the camera sees.

Stage 1 decodes each object's grasps in its own frame, free of the object itself (and, with the
labeller's support plane, of the table under it), but it cannot know the neighbours: in the
cluttered test scenes a third of the ground-truth positives of upright objects are blocked by a
neighbour within 5 cm. The depth image shows those neighbours. Each grasp's Panda hand, opened
to ``width + open_margin`` and swept back ``approach_backoff`` along ``-a`` (the labeller's
geometry, :meth:`~scenegrasp.gripper.PandaGripper.collision_boxes`), is tested against the
back-projected depth points: a grasp is dropped when an observed point lies inside one of its
boxes shrunk by ``tolerance`` on every side (the points in each box's circumsphere come from a
KD-tree, then an exact test in the box frame). ``tolerance`` absorbs depth noise and the table
points right under a finger that clears the table by the labeller's 2 mm. The observed points
are thinned to one per ``voxel`` cube first: a surface crossing a 2 cm finger still leaves
points inside it, and the test's cost follows the number of points within each box's reach.

Only what the camera sees is tested: a hand hitting an occluded part is not caught.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from scenegrasp.gripper import PandaGripper
from scenegrasp.inference.depth_refine import observed_points
from scenegrasp.predictions import Grasps
from scenegrasp.utils.fields import require_choice, require_numbers

if TYPE_CHECKING:
    from scenegrasp.inference.predictor import InferenceObject

__all__ = ["FILTER_MODES", "GraspFilterConfig", "filter_grasps", "free_of_points"]

FILTER_MODES = ("none", "depth")


@dataclass(frozen=True)
class GraspFilterConfig:
    """Settings of :func:`free_of_points` (``grasp_filter.*``); lengths in metres.

    Attributes:
        mode: ``"none"`` or ``"depth"``.
        open_margin: the hand opens to ``width + open_margin`` (the labeller's 2 cm).
        approach_backoff: the straight approach path checked along ``-a`` (the labeller's 5 cm).
        tolerance: how far inside a box an observed point may lie (depth noise).
        stride: back-project every ``stride``-th depth pixel in u and v.
        voxel: keep one observed point per cube of this size (0: all).
    """

    mode: str = "none"
    open_margin: float = 0.02
    approach_backoff: float = 0.05
    tolerance: float = 0.002
    stride: int = 2
    voxel: float = 0.004

    def __post_init__(self) -> None:
        require_choice(self, "grasp_filter", "mode", FILTER_MODES)
        lengths = ("open_margin", "approach_backoff", "tolerance", "voxel")
        require_numbers(self, "grasp_filter", lengths, minimum=0)
        require_numbers(self, "grasp_filter", ("stride",), integer=True, minimum=1)


def free_of_points(
    poses: np.ndarray,
    widths: np.ndarray,
    points: np.ndarray | cKDTree,
    cfg: GraspFilterConfig,
    gripper: PandaGripper | None = None,
) -> np.ndarray:
    """(G,) bool: the hand of each (G, 4, 4) grasp pose at its (G,) width clears the (M, 3)
    points (same frame; or a KD-tree of them, to share between calls) in the sense of the
    module docstring."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    widths = np.asarray(widths, dtype=np.float64).reshape(-1)
    if len(poses) == 0:
        return np.ones(0, dtype=bool)
    tree = points if isinstance(points, cKDTree) else cKDTree(np.asarray(points, np.float64))
    if tree.n == 0:
        return np.ones(len(poses), dtype=bool)
    grip = gripper if gripper is not None else PandaGripper()
    tol = cfg.tolerance
    boxes = grip.collision_boxes(
        np.minimum(widths + cfg.open_margin, grip.max_width), backoff=cfg.approach_backoff
    )
    n, n_boxes = boxes.shape[:2]
    rot = poses[:, None, :3, :3]  # box axes = the grasp frame's
    centre = np.einsum("gbij,gbj->gbi", np.broadcast_to(rot, (n, n_boxes, 3, 3)), boxes[:, :, 0])
    centre = (centre + poses[:, None, :3, 3]).reshape(-1, 3)
    half = boxes[:, :, 1].reshape(-1, 3) - tol
    near = tree.query_ball_point(centre, np.linalg.norm(half, axis=1).clip(min=0.0))
    counts = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(near))
    hit = np.zeros(n, dtype=bool)
    if counts.sum():
        box = np.repeat(np.arange(len(near)), counts)
        idx = np.concatenate([np.asarray(x, dtype=np.int64) for x in near if x])
        grasp = box // n_boxes
        local = np.einsum("kji,kj->ki", poses[grasp, :3, :3], tree.data[idx] - centre[box])
        inside = np.all(np.abs(local) < half[box], axis=1)
        hit[grasp[inside]] = True
    return ~hit


def observed_cloud(depth: np.ndarray, K: np.ndarray, cfg: GraspFilterConfig) -> cKDTree:
    """A KD-tree of the (H, W) metre depth's points through (3, 3) ``K``, thinned to one per
    ``cfg.voxel`` cube."""
    points = observed_points(depth, np.asarray(K, np.float64), cfg.stride)
    if cfg.voxel > 0 and len(points):
        _, first = np.unique(np.floor(points / cfg.voxel).astype(np.int64), axis=0,
                             return_index=True)  # fmt: skip
        points = points[np.sort(first)]
    return cKDTree(points)


def filter_grasps(
    objects: Sequence[InferenceObject], depth: np.ndarray, K: np.ndarray, cfg: GraspFilterConfig
) -> list[InferenceObject]:
    """The objects (camera frame of the (H, W) metre ``depth`` and (3, 3) ``K``) keeping only
    the grasps whose hand clears the observed points."""
    if cfg.mode == "none" or not objects:
        return list(objects)
    scene = observed_cloud(depth, K, cfg)
    out = []
    for obj in objects:
        keep = free_of_points(obj.grasp_poses, obj.grasp_widths, scene, cfg)
        out.append(
            dataclasses.replace(
                obj,
                grasps=Grasps(
                    obj.grasp_poses[keep], obj.grasp_widths[keep], obj.grasp_scores[keep]
                ),
            )
        )
    return out
