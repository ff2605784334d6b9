"""The stage-2 (SceneGrasp-Net) loss: five weighted terms (REFERENCE section 5).

::

    L = w_heatmap * MSE(sigmoid heatmap, Gaussian target)                  (x100)
      + w_embedding * masked L1(embedding, target; embedding_mask)        (x0.1)
      + w_pose * masked L1(pose, target; field_mask)                      (x0.1)
      + w_segmentation * cross-entropy(segmentation logits, class ids)    (x1)
      + w_depth * smooth-L1(depth, depth_target; depth_target > 0)        (x1)

Decisions:

* **Masks.** The field terms use the targets' own masks (``field_mask``, ``embedding_mask``:
  see :mod:`scenegrasp.data.scene_targets`), not ``heatmap > 0.3``: those masks hold the peak
  cells that inference reads and leave out unowned cells. A masked L1 is the mean of ``|p - t|``
  over the masked cells and all channels; with no masked cell it is exactly 0 (its gradient
  too), not NaN. Depth is compared only where the target has a reading (``> depth_min``).
* **Rotation.** The targets hold R row-major (9 numbers); they are encoded with
  :func:`~scenegrasp.models.scene_net.rotation.rotation_to_output` in the network's
  representation (``"9d"``: as is; ``"6d"``: the first two columns), so the L1 compares raw
  channels with raw channels. Translation (m) and scale (m) are compared as they are.
* **Units.** The public code multiplies the pose and embedding targets by 100; we do not (the
  targets are metres, unit rotations and raw embeddings). Multiply ``pose_weight`` /
  ``embedding_weight`` by 100 for the public code's gradient scale of an L1 term.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from scenegrasp.models.scene_net.rotation import rotation_channels, rotation_to_output

__all__ = [
    "LOSS_TERMS",
    "SceneLossConfig",
    "depth_loss",
    "encode_pose_target",
    "heatmap_loss",
    "masked_l1",
    "scene_loss",
    "segmentation_loss",
]

#: The weighted terms :func:`scene_loss` returns besides ``"loss"`` (their sum).
LOSS_TERMS = ("loss_heatmap", "loss_embedding", "loss_pose", "loss_segmentation", "loss_depth")


@dataclass(frozen=True)
class SceneLossConfig:
    """Weights and options of :func:`scene_loss` (defaults: REFERENCE section 5).

    Attributes:
        heatmap_weight: of the heatmap MSE (on the sigmoid).
        embedding_weight: of the embedding masked L1 (``embedding_mask``).
        pose_weight: of the pose masked L1 (``field_mask``).
        segmentation_weight: of the segmentation cross-entropy.
        depth_weight: of the depth smooth-L1.
        depth_beta: smooth-L1 transition point (m).
        depth_min: depth targets above this (m) count (0: every pixel with a reading).
        ignore_index: segmentation label excluded from the cross-entropy.
    """

    heatmap_weight: float = 100.0
    embedding_weight: float = 0.1
    pose_weight: float = 0.1
    segmentation_weight: float = 1.0
    depth_weight: float = 1.0
    depth_beta: float = 1.0
    depth_min: float = 0.0
    ignore_index: int = -100

    def __post_init__(self) -> None:
        for name in ("heatmap_weight", "embedding_weight", "pose_weight", "segmentation_weight",
                     "depth_weight", "depth_min"):  # fmt: skip
            value = float(getattr(self, name))
            if not value >= 0:
                raise ValueError(f"loss.{name} must be >= 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        if not float(self.depth_beta) > 0:
            raise ValueError(f"loss.depth_beta must be > 0, got {self.depth_beta!r}")
        object.__setattr__(self, "depth_beta", float(self.depth_beta))


def masked_l1(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean ``|pred - target|`` over the cells where ``mask`` holds and over all channels.

    Args:
        pred, target: (B, C, h, w).
        mask: (B, h, w) bool.

    Returns:
        a scalar; exactly 0 (and no gradient reaching ``pred``) when no cell is masked.
    """
    if pred.shape != target.shape or mask.shape != (pred.shape[0], *pred.shape[2:]):
        raise ValueError(
            f"masked_l1: pred {tuple(pred.shape)}, target {tuple(target.shape)} and mask "
            f"{tuple(mask.shape)} do not fit (B, C, h, w) / (B, h, w)"
        )
    m = mask.to(pred.dtype).unsqueeze(1)
    # where() rather than a product: a non-finite prediction outside the mask stays out
    diff = torch.where(m > 0, (pred - target).abs(), torch.zeros_like(pred))
    count = m.sum() * pred.shape[1]
    return diff.sum() / count.clamp_min(1.0)


def heatmap_loss(heatmap: Tensor, target: Tensor) -> Tensor:
    """MSE of the sigmoid heatmap (B, 1, H, W) against the Gaussian target (B, 1, H, W)."""
    return F.mse_loss(heatmap, target.to(heatmap.dtype))


def segmentation_loss(logits: Tensor, labels: Tensor, ignore_index: int = -100) -> Tensor:
    """Cross-entropy of (B, K, H, W) logits against (B, H, W) int64 class ids (pixel mean).

    0 when every pixel is ``ignore_index``.
    """
    valid = labels != ignore_index
    if not bool(valid.any()):
        return logits.sum() * 0.0
    return F.cross_entropy(logits, labels.long(), ignore_index=ignore_index)


def depth_loss(depth: Tensor, target: Tensor, beta: float = 1.0, minimum: float = 0.0) -> Tensor:
    """Smooth-L1 of (B, 1, H, W) depth (m) where ``target > minimum``; 0 with no such pixel."""
    valid = target > minimum
    per_pixel = F.smooth_l1_loss(depth, target.to(depth.dtype), reduction="none", beta=beta)
    per_pixel = torch.where(valid, per_pixel, torch.zeros_like(per_pixel))
    return per_pixel.sum() / valid.sum().to(depth.dtype).clamp_min(1.0)


def encode_pose_target(pose: Tensor, representation: str) -> Tensor:
    """(B, 13, h, w) targets ``[R row-major 9 | t 3 | s 1]`` -> (B, R + 4, h, w) in the network's
    rotation representation (``R`` = 9 for ``"9d"``, 6 for ``"6d"``)."""
    if pose.ndim != 4 or pose.shape[1] != 13:
        raise ValueError(f"pose targets must be (B, 13, h, w), got {tuple(pose.shape)}")
    rotation_channels(representation)
    b, _, h, w = pose.shape
    matrices = pose[:, :9].permute(0, 2, 3, 1).reshape(b, h, w, 3, 3)
    rot = rotation_to_output(matrices, representation).permute(0, 3, 1, 2)
    return torch.cat((rot, pose[:, 9:]), dim=1)


def scene_loss(
    outputs: Mapping[str, Tensor],
    batch: Mapping[str, Tensor],
    config: SceneLossConfig | None = None,
    representation: str = "9d",
) -> dict[str, Tensor]:
    """The stage-2 loss of one batch.

    Args:
        outputs: :class:`~scenegrasp.models.scene_net.network.SceneGraspNet` outputs
            (``heatmap`` (B, 1, H, W), ``segmentation`` (B, K, H, W), ``depth`` (B, 1, H, W),
            ``embedding`` (B, E, h, w), ``pose`` (B, R + 4, h, w)).
        batch: :class:`~scenegrasp.data.scene_data.SceneDataModule` batch keys ``heatmap``,
            ``segmentation``, ``depth_target``, ``embedding``, ``pose``, ``field_mask``,
            ``embedding_mask``.
        config: the weights (default :class:`SceneLossConfig`).
        representation: the network's rotation representation (``"9d"`` / ``"6d"``).

    Returns:
        ``"loss"`` (the weighted sum, with its graph), the weighted terms of
        :data:`LOSS_TERMS` (with graphs; they sum to ``"loss"``) and the unweighted pose parts
        ``"pose_rotation"``, ``"pose_translation"``, ``"pose_scale"`` (detached diagnostics).
    """
    cfg = config if config is not None else SceneLossConfig()
    pose_target = encode_pose_target(batch["pose"].to(outputs["pose"].dtype), representation)
    if pose_target.shape != outputs["pose"].shape:
        raise ValueError(
            f"pose output {tuple(outputs['pose'].shape)} does not fit the {representation!r} "
            f"targets {tuple(pose_target.shape)}"
        )
    field_mask = batch["field_mask"].bool()
    terms = {
        "loss_heatmap": cfg.heatmap_weight * heatmap_loss(outputs["heatmap"], batch["heatmap"]),
        "loss_embedding": cfg.embedding_weight
        * masked_l1(
            outputs["embedding"],
            batch["embedding"].to(outputs["embedding"].dtype),
            batch["embedding_mask"].bool(),
        ),
        "loss_pose": cfg.pose_weight * masked_l1(outputs["pose"], pose_target, field_mask),
        "loss_segmentation": cfg.segmentation_weight
        * segmentation_loss(outputs["segmentation"], batch["segmentation"], cfg.ignore_index),
        "loss_depth": cfg.depth_weight
        * depth_loss(outputs["depth"], batch["depth_target"], cfg.depth_beta, cfg.depth_min),
    }
    result: dict[str, Tensor] = {"loss": torch.stack(list(terms.values())).sum(), **terms}
    r = pose_target.shape[1] - 4
    with torch.no_grad():
        pred, tgt = outputs["pose"].detach(), pose_target
        for name, sl in (("rotation", slice(0, r)), ("translation", slice(r, r + 3)),
                         ("scale", slice(r + 3, r + 4))):  # fmt: skip
            result[f"pose_{name}"] = masked_l1(pred[:, sl], tgt[:, sl], field_mask)
    return result
