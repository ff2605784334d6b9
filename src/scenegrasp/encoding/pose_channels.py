"""The pose vector of a stride-8 cell: rotation channels, translation, scale, and its split."""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor

from scenegrasp.encoding.rotation import rotation_channels, rotation_from_output

__all__ = ["CELL_STRIDE", "PoseParts", "pose_channels", "split_pose"]

#: Pixels per cell of the stride-8 fields (pose, embedding).
CELL_STRIDE = 8


def pose_channels(representation: str) -> int:
    """Channels of the pose map: rotation (9 or 6) + translation (3) + scale (1)."""
    return rotation_channels(representation) + 4


class PoseParts(NamedTuple):
    """A pose vector split and decoded: rotation (..., 3, 3), translation (..., 3), scale (...)."""

    rotation: Tensor
    translation: Tensor
    scale: Tensor


def split_pose(pose: Tensor, representation: str = "9d", onnx_safe: bool = False) -> PoseParts:
    """(..., R + 4) pose vectors (e.g. read at heatmap peaks) -> rotation, translation, scale.

    The rotation is orthonormalised (det +1) by
    :func:`~scenegrasp.encoding.rotation.rotation_from_output` (``onnx_safe``: without
    SVD, see there). For a (B, R + 4, h, w) map, move the channels last first:
    ``pose.permute(0, 2, 3, 1)``.
    """
    r = rotation_channels(representation)
    if pose.shape[-1] != r + 4:
        raise ValueError(
            f"pose must have R + 4 = {r + 4} values in its last dim for rotation "
            f"{representation!r}, got shape {tuple(pose.shape)}"
        )
    rotation = rotation_from_output(pose[..., :r], representation, onnx_safe=onnx_safe)
    return PoseParts(rotation, pose[..., r : r + 3], pose[..., r + 3])
