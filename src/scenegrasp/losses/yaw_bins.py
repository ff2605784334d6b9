"""The yaw-bin term of the stage-2 loss (:mod:`scenegrasp.encoding.yaw_bins`).

At every ``field_mask`` cell whose owner has a yaw (not symmetric about its y axis: cameras,
laptops, and mugs unless their handle is known to be hidden), the cross-entropy of the K bin
logits against the bin of the owner's yaw, plus the L1 of that bin's residual against the
offset within it (in bin widths). The yaw is read from the ``pose`` target (its rotation and
translation), so it follows the same canonical frame as the rotation channels.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import Tensor

from scenegrasp.encoding.yaw_bins import has_yaw, yaw_angle, yaw_bin_targets
from scenegrasp.objects.categories import CATEGORIES

__all__ = ["owner_has_yaw", "yaw_bin_loss"]

_MUG_ID = CATEGORIES["mug"].nocs_id


def owner_has_yaw(instance_map: Tensor, gt_class_id: Tensor, gt_handle_visible: Tensor) -> Tensor:
    """(B, h, w) bool: the cell's owner has a defined yaw.

    Args:
        instance_map: (B, h, w) rows of the instance table, -1 for cells without an owner.
        gt_class_id: (B, M) class ids of the table.
        gt_handle_visible: (B, M) 1 / 0 for a mug whose handle is / is not visible, -1 unknown
            (an unknown handle keeps the mug's yaw, as the targets do).
    """
    rows = instance_map.long().clamp_min(0).flatten(1)
    cls = torch.gather(gt_class_id.long(), 1, rows).view_as(instance_map)
    handle = torch.gather(gt_handle_visible.long(), 1, rows).view_as(instance_map)
    hidden_handle = (cls == _MUG_ID) & (handle == 0)
    return (instance_map >= 0) & has_yaw(cls) & ~hidden_handle


def yaw_bin_loss(outputs: Mapping[str, Tensor], batch: Mapping[str, Tensor]) -> Tensor:
    """Cross-entropy plus residual L1 of the (B, 2K, h, w) ``yaw`` output at the cells of
    :func:`owner_has_yaw` within ``field_mask``; 0 (with a graph) for a network without yaw bins
    or a batch without such cells.

    ``batch`` keys: ``pose`` (B, 13, h, w) (``[R row-major | t | s]``), ``field_mask``,
    ``instance_map``, ``gt_class_id``, ``gt_handle_visible``.
    """
    if "yaw" not in outputs:
        return outputs["pose"].sum() * 0.0
    yaw_map = outputs["yaw"]
    bins = yaw_map.shape[1] // 2
    mask = batch["field_mask"].bool() & owner_has_yaw(
        batch["instance_map"], batch["gt_class_id"], batch["gt_handle_visible"]
    ).to(yaw_map.device)
    b, i, j = mask.nonzero().unbind(-1)
    if len(b) == 0:
        return yaw_map.sum() * 0.0
    target = batch["pose"].permute(0, 2, 3, 1)[b, i, j].to(torch.float64)  # (N, 13)
    with torch.no_grad():
        yaw = yaw_angle(target[:, :9].reshape(-1, 3, 3), target[:, 9:12])
        index, residual = yaw_bin_targets(yaw, bins)
    pred = yaw_map.permute(0, 2, 3, 1)[b, i, j]  # (N, 2K)
    classification = F.cross_entropy(pred[:, :bins], index)
    chosen = pred[:, bins:].gather(1, index[:, None])[:, 0]
    return classification + (chosen - residual.to(pred.dtype)).abs().mean()
