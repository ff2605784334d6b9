"""Franka Panda parallel-jaw gripper: geometry, grasp poses, keypoints and a collision model.

Grasp frame (Contact-GraspNet convention, REFERENCE section 3): origin at the gripper base,
``z`` = approach direction ``a``, ``x`` = baseline ``b`` (the closing direction), ``y = a x b``.
A grasp on surface point ``p`` with width ``w`` has pose (paper eq. 1)::

    R = [b, a x b, a]            (columns)
    t = p + (w / 2) b - d0 a

so ``p`` is the contact of the finger on the ``-x`` side, the other contact is ``p + w b`` and
the finger-pad centres sit at ``z = d0`` in the grasp frame.

All functions take NumPy arrays with arbitrary leading batch dimensions ``*B``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PandaGripper:
    """Panda hand dimensions in metres (REFERENCE section 3).

    The collision model is three boxes in the grasp frame: the palm (hand body) and two fingers.
    """

    max_width: float = 0.08  # w_max: full opening between the finger pads
    d0: float = 0.1034  # gripper base -> middle of the finger pads, along z
    finger_mount_z: float = 0.0584  # where the fingers leave the palm
    fingertip_z: float = 0.1122
    pad_size: float = 0.0175  # pads are pad_size x pad_size (y and z extent)
    finger_thickness: float = 0.02  # x extent of one finger body
    finger_depth: float = 0.02  # y extent of one finger body
    palm_half_width: float = 0.1025  # x half extent of the hand body (ACRONYM: +-0.10)
    palm_half_depth: float = 0.032  # y half extent (ACRONYM: +-0.032)
    palm_bottom_z: float = -0.026  # ACRONYM collision mesh starts at z = -0.026
    n_width_bins: int = 10
    friction: float = 0.5  # pad friction coefficient used by the antipodal test

    @property
    def bin_size(self) -> float:
        return self.max_width / self.n_width_bins

    def width_to_bin(self, width: np.ndarray) -> np.ndarray:
        """Width (m) -> bin index in [0, n_width_bins), shape as ``width``."""
        idx = np.floor(np.asarray(width) / self.bin_size).astype(np.int64)
        return np.clip(idx, 0, self.n_width_bins - 1)

    def bin_to_width(self, idx: np.ndarray) -> np.ndarray:
        """Bin index -> the bin's centre width (m): how a predicted width is decoded."""
        return (np.asarray(idx, dtype=np.float64) + 0.5) * self.bin_size

    def collision_boxes(self, open_width: float | np.ndarray, backoff: float = 0.0) -> np.ndarray:
        """The hand's collision boxes in the grasp frame.

        Args:
            open_width: finger opening (m), scalar or shape (*B,); clipped to [0, max_width].
            backoff: extend every box by this much along ``-z``. A box translated from ``-backoff``
                to 0 along ``z`` sweeps exactly the box extended by ``backoff`` towards ``-z``, so
                this is the exact swept volume of a straight approach of that length.

        Returns:
            (*B, 3, 2, 3): for [palm, finger at -x, finger at +x], the box centre and half extents.
        """
        w = np.clip(np.asarray(open_width, dtype=np.float64), 0.0, self.max_width)
        half_w = w / 2.0
        shape = w.shape
        boxes = np.zeros((*shape, 3, 2, 3))
        z_palm = (self.palm_bottom_z - backoff, self.finger_mount_z)
        boxes[..., 0, 0, :] = [0.0, 0.0, sum(z_palm) / 2]
        boxes[..., 0, 1, :] = [
            self.palm_half_width,
            self.palm_half_depth,
            (z_palm[1] - z_palm[0]) / 2,
        ]
        z_f = (self.finger_mount_z - backoff, self.fingertip_z)
        for k, sign in ((1, -1.0), (2, 1.0)):
            boxes[..., k, 0, 0] = sign * (half_w + self.finger_thickness / 2)
            boxes[..., k, 0, 2] = sum(z_f) / 2
            boxes[..., k, 1, 0] = self.finger_thickness / 2
            boxes[..., k, 1, 1] = self.finger_depth / 2
            boxes[..., k, 1, 2] = (z_f[1] - z_f[0]) / 2
        return boxes

    def control_points(self, width: float | np.ndarray) -> np.ndarray:
        """The 5 keypoints of the keypoint (6-DoF) loss in the grasp frame.

        Order: base centre, finger base at -x, finger base at +x, fingertip at -x, fingertip at +x.
        The fingers sit at ``x = +-width/2``. Shape (*B, 5, 3) for ``width`` of shape (*B,).
        """
        half_w = np.asarray(width, dtype=np.float64)[..., None] / 2.0
        zeros = np.zeros_like(half_w)
        xs = np.concatenate([zeros, -half_w, half_w, -half_w, half_w], axis=-1)
        zs = np.broadcast_to(
            np.array(
                [0.0, self.finger_mount_z, self.finger_mount_z, self.fingertip_z, self.fingertip_z]
            ),
            xs.shape,
        )
        return np.stack([xs, np.zeros_like(xs), zs], axis=-1)

    @staticmethod
    def symmetric_control_points(points: np.ndarray) -> np.ndarray:
        """The same keypoints with the two fingers swapped (the gripper's 180 deg symmetry about z)."""
        return points[..., [0, 2, 1, 4, 3], :]


def orthonormal_grasp_axes(
    approach: np.ndarray, baseline: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Gram-Schmidt: unit baseline ``b`` and the unit approach ``a`` made perpendicular to it.

    Shapes (*B, 3) in and out. Raises ValueError on zero or parallel inputs.
    """
    b = np.asarray(baseline, dtype=np.float64)
    bn = np.linalg.norm(b, axis=-1, keepdims=True)
    if np.any(bn < 1e-12):
        raise ValueError("baseline vector has zero length")
    b = b / bn
    a = np.asarray(approach, dtype=np.float64)
    a = a - np.sum(a * b, axis=-1, keepdims=True) * b
    an = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(an < 1e-9):
        raise ValueError("approach is parallel to baseline")
    return a / an, b


def grasp_pose(
    contact: np.ndarray,
    approach: np.ndarray,
    baseline: np.ndarray,
    width: np.ndarray | float,
    d0: float = PandaGripper.d0,
) -> np.ndarray:
    """4x4 grasp poses from contact point ``p``, approach ``a``, baseline ``b`` and width (eq. 1).

    Args:
        contact: (*B, 3) contact points; approach, baseline: (*B, 3) (orthonormalised here);
        width: (*B,) or scalar, metres; d0: base-to-pad distance.
    Returns:
        (*B, 4, 4) homogeneous transforms grasp frame -> the frame of ``contact``.
    """
    a, b = orthonormal_grasp_axes(approach, baseline)
    p = np.asarray(contact, dtype=np.float64)
    w = np.broadcast_to(np.asarray(width, dtype=np.float64), p.shape[:-1])[..., None]
    pose = np.zeros((*p.shape[:-1], 4, 4))
    pose[..., :3, 0] = b
    pose[..., :3, 1] = np.cross(a, b)
    pose[..., :3, 2] = a
    pose[..., :3, 3] = p + w / 2.0 * b - d0 * a
    pose[..., 3, 3] = 1.0
    return pose


def grasp_params_from_pose(
    pose: np.ndarray, width: np.ndarray | float, d0: float = PandaGripper.d0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`grasp_pose`: (contact, approach, baseline), each (*B, 3)."""
    pose = np.asarray(pose, dtype=np.float64)
    b = pose[..., :3, 0]
    a = pose[..., :3, 2]
    w = np.broadcast_to(np.asarray(width, dtype=np.float64), pose.shape[:-2])[..., None]
    contact = pose[..., :3, 3] - w / 2.0 * b + d0 * a
    return contact, a, b


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (*B, 4, 4) poses to (*B, M, 3) points."""
    return points @ np.swapaxes(pose[..., :3, :3], -1, -2) + pose[..., None, :3, 3]
