"""The analytic success of each grasp: collision free, both pads on one object, in both friction cones."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from scenegrasp.evaluation.grasp_success.scene_geometry import SceneGeometry
from scenegrasp.grasps.collision import boxes_collide

_COLLISION_CHUNK = 4096  # grasps per box-test pass


@dataclass
class GraspCheck:
    """Per-grasp outcome of :func:`check_grasps`; every array has length G.

    Attributes:
        collision_free, contact, in_cone, success: the three tests and their conjunction.
        inst_id: the object both pads touch (-1: none).
        assigned_inst: ``inst_id``, else the object one pad touches, else the object nearest to
            the pads' midpoint (-1 only in a scene without objects).
        contacts: (G, 2, 3) the two pads' first hits (NaN where a pad meets nothing in reach).
        seconds: wall time of the check.
    """

    collision_free: np.ndarray
    contact: np.ndarray
    in_cone: np.ndarray
    success: np.ndarray
    inst_id: np.ndarray
    assigned_inst: np.ndarray
    contacts: np.ndarray
    seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.success)

    @property
    def success_rate(self) -> float:
        return float(self.success.mean()) if len(self) else float("nan")


def check_grasps(
    geometry: SceneGeometry,
    poses: np.ndarray,
    widths: np.ndarray | float,
    *,
    open_margin: float = 0.02,
    friction: float = 0.5,
    clearance: float = 0.0,
    approach_backoff: float = 0.0,
    collision_tolerance: float = 1e-3,
) -> GraspCheck:
    """Check grasps against the ground truth (module docstring: collision, contact, cone).

    Args:
        geometry: the scene.
        poses: (G, 4, 4) grasp poses in the camera frame.
        widths: (G,) or scalar predicted widths (m); the hand opens to
            ``min(width + open_margin, w_max)``.
        friction: mu of the cone test.
        clearance: extra distance the open hand must keep from obstacles (0 = touching is free).
        approach_backoff: also check the straight approach path this far back along ``-a``.
        collision_tolerance: leaf radius of the box test (its conservativeness).

    Returns:
        a :class:`GraspCheck`.
    """
    t0 = time.perf_counter()
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (G, 4, 4), got {poses.shape}")
    n = len(poses)
    widths = np.broadcast_to(np.asarray(widths, dtype=np.float64), (n,))
    if not np.all(np.isfinite(widths)) or np.any(widths < 0):
        raise ValueError("widths must be finite and >= 0")
    if friction < 0 or open_margin < 0:
        raise ValueError("friction and open_margin must be >= 0")
    grip = geometry.gripper
    open_w = np.minimum(widths + open_margin, grip.max_width)

    boxes = grip.collision_boxes(open_w, backoff=approach_backoff)
    collides = np.zeros(n, dtype=bool)
    # in chunks: one breadth-first pass over 20k grasps' leaves runs 3x slower per grasp (memory)
    for s in range(0, n, _COLLISION_CHUNK):
        part = slice(s, s + _COLLISION_CHUNK)
        collides[part] = boxes_collide(geometry.world, poses[part], boxes[part],
                                       margin=clearance, min_radius=collision_tolerance)  # fmt: skip

    b, a = poses[:, :3, 0], poses[:, :3, 2]
    middle = poses[:, :3, 3] + grip.d0 * a  # midpoint of the pads
    half = (open_w / 2.0)[:, None]
    # rows 0..G-1: the pad at -x closing along +b; rows G..2G-1: the pad at +x along -b
    origins = np.concatenate([middle - half * b, middle + half * b])
    directions = np.concatenate([b, -b])
    owner, dist, normal = geometry.first_hits(origins, directions)
    owner = np.where(dist <= np.concatenate([half[:, 0], half[:, 0]]) + 1e-9, owner, -1)
    (own_l, own_r), (n_l, n_r) = owner.reshape(2, n), normal.reshape(2, n, 3)
    contact = (own_l >= 0) & (own_l == own_r)
    cos_cone = np.cos(np.arctan(friction))
    in_cone = (
        contact
        & (-np.einsum("ij,ij->i", n_l, b) >= cos_cone)
        & (np.einsum("ij,ij->i", n_r, b) >= cos_cone)
    )
    ids = geometry.inst_ids
    inst = np.where(contact, ids[np.maximum(own_l, 0)] if len(ids) else -1, -1)

    travel = np.where(owner >= 0, dist, np.nan)[:, None]
    contacts = (origins + travel * directions).reshape(2, n, 3)
    return GraspCheck(
        collision_free=~collides,
        contact=contact,
        in_cone=in_cone,
        success=~collides & contact & in_cone,
        inst_id=inst.astype(np.int64),
        assigned_inst=_assign(geometry, inst, own_l, own_r, middle),
        contacts=np.swapaxes(contacts, 0, 1),
        seconds=time.perf_counter() - t0,
    )


def _assign(
    geometry: SceneGeometry,
    inst: np.ndarray,
    own_l: np.ndarray,
    own_r: np.ndarray,
    middle: np.ndarray,
) -> np.ndarray:
    """(G,) the contacted object, else one pad's, else the nearest object's inst id."""
    ids = geometry.inst_ids
    if not len(ids):
        return np.full(len(inst), -1, dtype=np.int64)
    one = np.where(own_l >= 0, own_l, own_r)
    out = np.where(inst >= 0, inst, np.where(one >= 0, ids[np.maximum(one, 0)], -1))
    rest = np.nonzero(out < 0)[0]
    if len(rest):
        out[rest] = ids[np.argmin(geometry.object_distances(middle[rest]), axis=1)]
    return out.astype(np.int64)
