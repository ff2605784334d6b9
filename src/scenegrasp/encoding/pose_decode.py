"""Pose channels read at cells -> camera-frame rotation, translation and scale (absolute or anchored)."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor

from scenegrasp.encoding.nocs_fit import fit_detections
from scenegrasp.encoding.pose_anchor import (
    PoseAnchor,
    anchor_depth,
    decode_anchored,
    scale_reference,
)
from scenegrasp.encoding.pose_channels import CELL_STRIDE, PoseParts, split_pose
from scenegrasp.encoding.yaw_bins import apply_yaw_bins

__all__ = ["nocs_refined", "pose_from_channels"]


def nocs_refined(
    outputs: Mapping[str, Tensor],
    image_index: int,
    anchor: PoseAnchor,
    class_id: Tensor,
    peaks: Tensor,
    rotation: Tensor,
    translation: Tensor,
    scale: Tensor,
) -> PoseParts:
    """The detections' pose with the NOCS-map fit where it succeeded (``anchor.nocs_pose``:
    the rotation only, or rotation, translation and scale)."""
    if "nocs" not in outputs:
        raise ValueError("decoding asks for the NOCS fit but the outputs have no 'nocs' map")
    fit = fit_detections(
        class_id, peaks, translation, scale.clamp_min(1e-3),
        outputs["segmentation"][image_index], outputs["nocs"][image_index],
        anchor.depth[image_index, 0].to(translation.dtype), anchor.intrinsics[image_index],
    )  # fmt: skip
    ok = fit.valid & torch.isfinite(fit.rotation).flatten(1).all(1)
    rotation = torch.where(ok[:, None, None], fit.rotation.to(rotation.dtype), rotation)
    if anchor.nocs_pose == "all":
        translation = torch.where(ok[:, None], fit.translation.to(translation.dtype), translation)
        scale = torch.where(ok, fit.scale.to(scale.dtype), scale)
    return PoseParts(rotation, translation, scale)


def pose_from_channels(
    pose: Tensor,
    batch: Tensor,
    cell_v: Tensor,
    cell_u: Tensor,
    representation: str = "9d",
    anchor: PoseAnchor | None = None,
    stride: int = CELL_STRIDE,
    onnx_safe: bool = False,
    class_id: Tensor | None = None,
    yaw: Tensor | None = None,
) -> PoseParts:
    """(N, R + 4) pose channels read at N cells (image ``batch``, row ``cell_v``, column
    ``cell_u``) -> camera-frame rotation (N, 3, 3), translation (N, 3) m, scale (N,) m.

    ``anchor``: the input depth and intrinsics of an ``"anchored"`` network; ``None``: the
    channels are absolute. ``class_id`` (N,): the objects' classes (for a scale prior and the
    yaw bins). ``yaw`` (N, 2K): the ``yaw`` channels at the same cells, if the network has them.
    """
    if anchor is None or not anchor.anchored:
        parts = split_pose(pose, representation, onnx_safe=onnx_safe)
    else:
        z_anchor = anchor_depth(anchor.depth, batch, cell_v, cell_u, stride)
        k = anchor.intrinsics.to(pose.dtype)[batch]
        parts = decode_anchored(pose, cell_v, cell_u, z_anchor, k, stride, representation,
                                onnx_safe, scale_reference(anchor, class_id))  # fmt: skip
    if yaw is None:
        return parts
    if class_id is None:
        raise ValueError("decoding yaw bins needs the objects' class ids")
    rotation = apply_yaw_bins(parts.rotation, parts.translation, yaw, class_id)
    return PoseParts(rotation, parts.translation, parts.scale)
