"""Yaw as classification over bins plus a residual, for the classes without a symmetry axis.

The 9-D / 6-D regression learns an object's up axis (its tilt) but not its yaw, the rotation
about that axis (issue 15: ~80 deg held out for cameras, laptops and mugs, as bad as a constant
guess). A regression of 9 numbers averages the modes of an ambiguous yaw into a rotation that is
none of them; a classifier over yaw bins keeps the modes apart and gets a cross-entropy signal
at every cell. With ``yaw_bins = K > 0`` the network has a ``yaw`` output of 2K channels at
stride 8: K bin logits, then K residuals, and decoding replaces the regressed rotation's yaw by
the best bin's ``centre + residual x width`` (:func:`apply_yaw_bins`).

The yaw is measured about the object's canonical y axis (up), from the direction to the camera
(:func:`toward_camera_basis`): it is the angle of the object's z axis from ``-t`` projected onto
the plane normal to y. That is the rule :func:`~scenegrasp.data.scene_targets.
canonical_symmetric_rotation` uses for symmetric objects (their yaw is 0), with the same
fallbacks, and it depends on what the image shows (the up axis and the viewing ray) only, so an
object that looks the same anywhere in the image has the same yaw. Bin k is centred at
``2 pi k / K``; its residual is the offset from that centre in bin widths, in [-0.5, 0.5).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from scenegrasp.objects.categories import ID_TO_CATEGORY

__all__ = [
    "apply_yaw_bins",
    "has_yaw",
    "toward_camera_basis",
    "with_yaw",
    "yaw_angle",
    "yaw_bin_targets",
    "yaw_from_bins",
]

_EPS = 1e-6


def toward_camera_basis(up: Tensor, translation: Tensor) -> tuple[Tensor, Tensor]:
    """(N, 3) up axes and (N, 3) camera-frame positions -> ``(ref, side)``, each (N, 3) unit.

    ``ref``: the direction to the camera (``-t``) projected onto the plane normal to ``up``
    (camera -z, then camera x, where that projection vanishes); ``side = up x ref``.
    """
    up = up / up.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    ref = torch.zeros_like(up)
    done = torch.zeros(up.shape[:-1], dtype=torch.bool, device=up.device)
    fallbacks = (
        -translation,
        up.new_tensor([0.0, 0.0, -1.0]).expand_as(up),
        up.new_tensor([1.0, 0.0, 0.0]).expand_as(up),
    )
    for candidate in fallbacks:
        p = candidate / candidate.norm(dim=-1, keepdim=True).clamp_min(_EPS)
        p = p - (p * up).sum(-1, keepdim=True) * up
        norm = p.norm(dim=-1, keepdim=True)
        use = ~done & (norm[..., 0] > _EPS)
        ref = torch.where(use[..., None], p / norm.clamp_min(_EPS), ref)
        done = done | use
    return ref, torch.linalg.cross(up, ref, dim=-1)


def yaw_angle(rotation: Tensor, translation: Tensor) -> Tensor:
    """(N, 3, 3) canonical -> camera rotations at (N, 3) positions -> (N,) yaw in (-pi, pi]."""
    ref, side = toward_camera_basis(rotation[..., :, 1], translation)
    z = rotation[..., :, 2]
    return torch.atan2((z * side).sum(-1), (z * ref).sum(-1))


def with_yaw(rotation: Tensor, translation: Tensor, yaw: Tensor) -> Tensor:
    """(N, 3, 3) rotations with their up axis kept and their yaw set to (N,) ``yaw``."""
    up = rotation[..., :, 1]
    up = up / up.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    ref, side = toward_camera_basis(up, translation)
    z = torch.cos(yaw)[..., None] * ref + torch.sin(yaw)[..., None] * side
    x = torch.linalg.cross(up, z, dim=-1)
    return torch.stack((x, up, z), dim=-1)


def yaw_bin_targets(yaw: Tensor, bins: int) -> tuple[Tensor, Tensor]:
    """(N,) yaw (rad) -> (N,) int64 bin index and (N,) residual in bin widths, in [-0.5, 0.5)."""
    width = 2.0 * math.pi / bins
    position = torch.remainder(yaw / width + 0.5, float(bins))  # [0, K): bin k covers [k, k+1)
    index = position.floor().long().clamp(0, bins - 1)
    return index, position - index.to(position.dtype) - 0.5


def yaw_from_bins(output: Tensor) -> Tensor:
    """(N, 2K) yaw channels (K logits, K residuals) -> (N,) yaw (rad) of the best bin."""
    bins = output.shape[-1] // 2
    index = output[..., :bins].argmax(dim=-1, keepdim=True)
    residual = output[..., bins:].gather(-1, index)[..., 0]
    return (index[..., 0].to(output.dtype) + residual) * (2.0 * math.pi / bins)


_SYMMETRIC = tuple(sorted(i for i, c in ID_TO_CATEGORY.items() if c.symmetric))


def has_yaw(class_id: Tensor) -> Tensor:
    """(N,) bool: the classes whose yaw decoding reads from bins (every object class without a
    symmetry axis; mugs included, whose handle may or may not be seen)."""
    symmetric = torch.tensor(_SYMMETRIC, dtype=class_id.dtype, device=class_id.device)
    return (class_id > 0) & ~torch.isin(class_id, symmetric)


def apply_yaw_bins(rotation: Tensor, translation: Tensor, yaw_output: Tensor,
                   class_id: Tensor) -> Tensor:  # fmt: skip
    """(N, 3, 3) decoded rotations with the yaw of (N, 2K) ``yaw_output`` where
    :func:`has_yaw` of (N,) ``class_id``; the rest (symmetric, background) unchanged."""
    binned = with_yaw(rotation, translation, yaw_from_bins(yaw_output.to(rotation.dtype)))
    return torch.where(has_yaw(class_id)[:, None, None], binned, rotation)
