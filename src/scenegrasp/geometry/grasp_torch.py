"""Torch versions of the grasp pose (paper eq. 1) and the gripper keypoints, for losses on GPU.

The numbers (d0, finger heights, the finger swap) come from :class:`scenegrasp.gripper.PandaGripper`
and :func:`scenegrasp.gripper.grasp_pose`; this module only re-expresses them with differentiable
torch ops and arbitrary leading batch dimensions ``*B``.

Grasp frame (REFERENCE section 3): origin at the gripper base, ``x`` = baseline ``b`` (closing
direction), ``z`` = approach ``a``. A grasp on contact ``p`` with width ``w``::

    R = [b, a x b, a]            (columns)
    t = p + (w / 2) b - d0 a

so ``p`` is the contact of the finger on the ``-x`` side and the other contact is ``p + w b``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from scenegrasp.gripper import PandaGripper

_DEFAULT_GRIPPER = PandaGripper()

# The finger swap of the 5 keypoints, read off PandaGripper.symmetric_control_points (applied to
# the keypoint indices) so that the order is defined in one place only.
FINGER_SWAP: tuple[int, ...] = tuple(
    int(i) for i in PandaGripper.symmetric_control_points(np.arange(5)[:, None])[:, 0]
)


def orthonormal_grasp_axes(
    approach: Tensor, baseline: Tensor, eps: float = 1e-12
) -> tuple[Tensor, Tensor]:
    """Gram-Schmidt: unit baseline ``b`` and the approach made perpendicular to it, normalised.

    Args:
        approach, baseline: (*B, 3).
        eps: norms are clamped to at least ``eps`` (no error is raised, unlike the NumPy version:
            a data-dependent check would force a host sync inside a training step).
    Returns:
        (a, b), each (*B, 3).
    """
    b = baseline / baseline.norm(dim=-1, keepdim=True).clamp_min(eps)
    a = approach - (approach * b).sum(dim=-1, keepdim=True) * b
    a = a / a.norm(dim=-1, keepdim=True).clamp_min(eps)
    return a, b


def grasp_rotation_translation(
    contact: Tensor,
    approach: Tensor,
    baseline: Tensor,
    width: Tensor | float,
    d0: float = PandaGripper.d0,
    orthonormalize: bool = True,
) -> tuple[Tensor, Tensor]:
    """Eq. 1 as (R, t): rotation grasp frame -> contact frame and gripper-base position.

    Args:
        contact: (*B, 3) contact points ``p`` (metres, for metric widths and ``d0``).
        approach, baseline: (*B, 3); orthonormalised first unless ``orthonormalize=False`` (use
            that when they already are, e.g. network outputs).
        width: (*B,) or scalar, metres.
        d0: gripper base -> finger-pad centre distance (m).
    Returns:
        R (*B, 3, 3) with columns [b, a x b, a]; t (*B, 3) = p + w/2 b - d0 a.
    """
    if orthonormalize:
        approach, baseline = orthonormal_grasp_axes(approach, baseline)
    w = torch.as_tensor(width, dtype=contact.dtype, device=contact.device)
    w = torch.broadcast_to(w, contact.shape[:-1]).unsqueeze(-1)
    rot = torch.stack([baseline, torch.cross(approach, baseline, dim=-1), approach], dim=-1)
    t = contact + 0.5 * w * baseline - d0 * approach
    return rot, t


def grasp_pose(
    contact: Tensor,
    approach: Tensor,
    baseline: Tensor,
    width: Tensor | float,
    d0: float = PandaGripper.d0,
    orthonormalize: bool = True,
) -> Tensor:
    """(*B, 4, 4) homogeneous grasp poses, the torch twin of :func:`scenegrasp.gripper.grasp_pose`."""
    rot, t = grasp_rotation_translation(contact, approach, baseline, width, d0, orthonormalize)
    pose = torch.zeros((*t.shape[:-1], 4, 4), dtype=t.dtype, device=t.device)
    pose[..., :3, :3] = rot
    pose[..., :3, 3] = t
    pose[..., 3, 3] = 1.0
    return pose


def gripper_control_points(width: Tensor, gripper: PandaGripper = _DEFAULT_GRIPPER) -> Tensor:
    """The 5 keypoints of :meth:`PandaGripper.control_points` in the grasp frame, in torch.

    Order: base centre, finger base at -x, finger base at +x, fingertip at -x, fingertip at +x;
    fingers at ``x = +-width/2``. ``width`` (*B,) metres -> (*B, 5, 3).
    """
    half = 0.5 * width.unsqueeze(-1)
    zero = torch.zeros_like(half)
    xs = torch.cat([zero, -half, half, -half, half], dim=-1)
    zs = xs.new_tensor(
        [
            0.0,
            gripper.finger_mount_z,
            gripper.finger_mount_z,
            gripper.fingertip_z,
            gripper.fingertip_z,
        ]
    ).expand_as(xs)
    return torch.stack([xs, torch.zeros_like(xs), zs], dim=-1)


def symmetric_control_points(points: Tensor) -> Tensor:
    """The keypoints (*B, 5, 3) with the two fingers swapped (the gripper's 180 deg symmetry)."""
    return points[..., list(FINGER_SWAP), :]


def grasp_keypoints(
    contact: Tensor,
    approach: Tensor,
    baseline: Tensor,
    width: Tensor,
    d0: float = PandaGripper.d0,
    gripper: PandaGripper = _DEFAULT_GRIPPER,
    orthonormalize: bool = True,
) -> Tensor:
    """The 5 gripper keypoints of the grasps (p, a, b, w) in the frame of ``contact``.

    Args:
        contact, approach, baseline: (*B, 3); width: (*B,) metres.
    Returns:
        (*B, 5, 3) = t + R @ control_points(w), with (R, t) from eq. 1.
    """
    rot, t = grasp_rotation_translation(contact, approach, baseline, width, d0, orthonormalize)
    local = gripper_control_points(width, gripper)
    return torch.einsum("...ij,...kj->...ki", rot, local) + t.unsqueeze(-2)
