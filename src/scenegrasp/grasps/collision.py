"""Batched collision tests of oriented boxes against signed distance fields.

The gripper is a few boxes; a grasp collides when any box overlaps an obstacle. Each box is tested
by adaptive subdivision against a signed distance function ``f`` (negative inside obstacles):

- a (sub-)box of circumradius ``r`` whose centre has ``f(c) > r + margin`` is certainly free
  (distance fields are 1-Lipschitz);
- a centre with ``f(c) <= margin`` is certainly in collision;
- otherwise the box is halved along its long sides, down to a leaf radius ``min_radius``; a leaf
  still undecided counts as a collision, so the test is conservative: it may report a collision
  for a box that comes within ``min_radius + margin`` of an obstacle, never miss a real one
  (up to the field's own error, which callers put into ``margin``).

Work is done breadth-first over all boxes of all grasps at once, and a grasp is dropped as soon as
one of its leaves collides, so cost follows the boundary, not the volume.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from scenegrasp.geometry.sdf import SDFGrid

DistanceFn = Callable[[np.ndarray], np.ndarray]


@dataclass
class CollisionWorld:
    """Obstacles in one frame: distance grids (each with a pose) and half-spaces.

    ``world(points)`` is the signed distance to the union of obstacles (the minimum).
    """

    grids: list[tuple[SDFGrid, np.ndarray | None]] = field(default_factory=list)  # None: identity
    planes: list[tuple[np.ndarray, float]] = field(default_factory=list)

    def add_grid(self, grid: SDFGrid, pose: np.ndarray | None = None) -> CollisionWorld:
        """Add a field given in its own frame, placed by the rigid 4x4 ``pose`` (default identity)."""
        self.grids.append((grid, None if pose is None else np.asarray(pose, dtype=np.float64)))
        return self

    def add_plane(self, normal: Sequence[float], offset: float) -> CollisionWorld:
        """Add the solid half-space ``{x : n . x < offset}`` (``n`` normalised here), e.g. a table."""
        n = np.asarray(normal, dtype=np.float64)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            raise ValueError("plane normal has zero length")
        self.planes.append((n / norm, float(offset) / float(norm)))
        return self

    @property
    def error_bound(self) -> float:
        return max((g.error_bound for g, _ in self.grids), default=0.0)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (M,) at (M, 3) points; +inf for an empty world."""
        out = np.full(len(points), np.inf)
        for grid, pose in self.grids:
            local = points if pose is None else (points - pose[:3, 3]) @ pose[:3, :3]
            out = np.minimum(out, grid(local))
        for normal, offset in self.planes:
            out = np.minimum(out, points @ normal - offset)
        return out


def boxes_collide(
    distance: DistanceFn,
    poses: np.ndarray,
    boxes: np.ndarray,
    margin: float = 0.0,
    min_radius: float = 1e-3,
) -> np.ndarray:
    """Whether any of each grasp's boxes overlaps an obstacle.

    Args:
        distance: signed distance function, (M, 3) -> (M,), negative inside obstacles.
        poses: (G, 4, 4) frames in which the boxes are axis-aligned (e.g. grasp poses).
        boxes: (B, 2, 3) or (G, B, 2, 3): per box its centre and half extents in that frame.
        margin: clearance required between boxes and obstacles (add the field's error here).
        min_radius: leaf circumradius where subdivision stops (the test's own conservativeness).

    Returns:
        (G,) bool, True where some box collides.
    """
    poses = np.asarray(poses, dtype=np.float64)
    n_grasps = len(poses)
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.ndim == 3:
        boxes = np.broadcast_to(boxes, (n_grasps, *boxes.shape))
    if boxes.shape[0] != n_grasps or boxes.shape[-2:] != (2, 3):
        raise ValueError(f"boxes must be (B, 2, 3) or (G, B, 2, 3), got {boxes.shape}")
    if min_radius <= 0:
        raise ValueError("min_radius must be positive")

    n_boxes = boxes.shape[1]
    grasp = np.repeat(np.arange(n_grasps), n_boxes)
    rot = poses[:, :3, :3]
    # centres kept in the world frame; half extents in the box frame (axis k = rot[:, :, k])
    centre = np.einsum("gij,gbj->gbi", rot, boxes[:, :, 0]) + poses[:, None, :3, 3]
    centre = centre.reshape(-1, 3)
    half = boxes[:, :, 1].reshape(-1, 3).copy()
    hit = np.zeros(n_grasps, dtype=bool)

    while len(grasp):
        d = distance(centre)
        radius = np.sqrt(np.einsum("ij,ij->i", half, half))
        collide = (d <= margin) | ((radius <= min_radius) & (d <= radius + margin))
        hit[grasp[collide]] = True
        undecided = (d <= radius + margin) & ~collide
        undecided &= ~hit[grasp]
        if not undecided.any():
            break
        grasp, centre, half = grasp[undecided], centre[undecided], half[undecided]
        grasp, centre, half = _split(grasp, centre, half, rot)
    return hit


def _split(
    grasp: np.ndarray, centre: np.ndarray, half: np.ndarray, rot: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Halve each box along its longest axis (two children per box); centres in world frame."""
    axis = np.argmax(half, axis=1)
    rows = np.arange(len(half))
    child_half = half.copy()
    child_half[rows, axis] /= 2.0
    offset = rot[grasp, :, axis] * child_half[rows, axis, None]
    return (
        np.concatenate([grasp, grasp]),
        np.concatenate([centre - offset, centre + offset]),
        np.concatenate([child_half, child_half]),
    )
