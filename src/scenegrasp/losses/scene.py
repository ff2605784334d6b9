"""The stage-2 (SceneGrasp-Net) loss: weighted terms (REFERENCE section 5, and a NOCS term).

::

    L = w_heatmap * MSE(sigmoid heatmap, Gaussian target)                  (x100)
      + w_embedding * masked L1(embedding, target; embedding_mask)        (x0.1)
      + w_pose * masked L1(pose, target; field_mask)                      (x0.1)
      + w_segmentation * cross-entropy(segmentation logits, class ids)    (x1)
      + w_depth * smooth-L1(depth, depth_target; depth_target > 0)        (x1)
      + w_nocs * masked L1(nocs, NOCS map; nocs_mask)                      (x3, NOCS head only)
      + w_cell_class * cross-entropy(cell_class logits, class of each cell's centre pixel)
                                                                          (x1, class_head="cell")
      + w_yaw * (cross-entropy(yaw bins) + L1(bin residual)), cells with a yaw   (x1, yaw_bins > 0)

Decisions:

* **Masks.** The field terms use the targets' own masks (``field_mask``, ``embedding_mask``:
  see :mod:`scenegrasp.data.scene_targets`), not ``heatmap > 0.3``: those masks hold the peak
  cells that inference reads and leave out unowned cells. A masked L1 is the mean of ``|p - t|``
  over the masked cells and all channels; with no masked cell it is exactly 0 (its gradient
  too), not NaN. Depth is compared only where the target has a reading (``> depth_min``).
* **Rotation.** The targets hold R row-major (9 numbers); they are encoded with
  :func:`~scenegrasp.encoding.rotation.rotation_to_output` in the network's
  representation (``"9d"``: as is; ``"6d"``: the first two columns), so the L1 compares raw
  channels with raw channels. ``pose_encoding="absolute"``: translation (m) and scale (m) are
  compared as they are; ``"anchored"``: every target is first encoded relative to its cell,
  the cell's observed input depth and its viewing ray
  (:mod:`~scenegrasp.encoding.pose_anchor`), which needs the batch's input ``depth``
  and ``intrinsics``.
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

from scenegrasp.encoding.pose_anchor import (
    PoseAnchor,
    anchor_for,
    anchored_targets_at,
    check_pose_encoding,
)
from scenegrasp.encoding.pose_channels import CELL_STRIDE
from scenegrasp.encoding.rotation import rotation_channels, rotation_to_output
from scenegrasp.losses.yaw_bins import yaw_bin_loss
from scenegrasp.utils.fields import require_choice, require_numbers

__all__ = [
    "HEATMAP_LOSSES",
    "LOSS_TERMS",
    "SEGMENTATION_BALANCES",
    "SceneLossConfig",
    "cell_class_loss",
    "depth_loss",
    "encode_pose_target",
    "heatmap_focal_loss",
    "heatmap_loss",
    "masked_l1",
    "nocs_loss",
    "owner_classes",
    "pose_pairs",
    "scene_loss",
    "segmentation_loss",
]

#: The reductions of the segmentation cross-entropy :class:`SceneLossConfig` offers.
SEGMENTATION_BALANCES = ("pixel", "class")

#: The heatmap terms :class:`SceneLossConfig` offers.
HEATMAP_LOSSES = ("mse", "focal")
#: The weighted terms :func:`scene_loss` returns besides ``"loss"`` (their sum).
LOSS_TERMS = ("loss_heatmap", "loss_embedding", "loss_pose", "loss_segmentation", "loss_depth",
              "loss_nocs", "loss_cell_class", "loss_yaw")  # fmt: skip


@dataclass(frozen=True)
class SceneLossConfig:
    """Weights and options of :func:`scene_loss` (defaults: REFERENCE section 5).

    Attributes:
        heatmap_weight: of the heatmap term.
        heatmap_loss: ``"mse"`` (the paper's, on the sigmoid; weight 100) or ``"focal"``
            (:func:`heatmap_focal_loss` on the logits; weight about 1).
        embedding_weight: of the embedding masked L1 (``embedding_mask``).
        pose_weight: of the pose masked L1 (``field_mask``).
        segmentation_weight: of the segmentation cross-entropy.
        segmentation_balance: ``"pixel"`` (the paper's mean over pixels, which background
            dominates) or ``"class"`` (the mean over the classes present in the batch of each
            class's pixel-mean cross-entropy: every class, background included, weighs the same).
        depth_weight: of the depth smooth-L1.
        depth_beta: smooth-L1 transition point (m).
        depth_min: depth targets above this (m) count (0: every pixel with a reading).
        ignore_index: segmentation label excluded from the cross-entropy.
        nocs_weight: of the NOCS-map L1 (``nocs_mask`` pixels; only for a network with a
            NOCS head, 0 otherwise).
        cell_class_weight: of the ``cell_class`` cross-entropy (only for a network with
            ``class_head="cell"``, 0 otherwise), reduced as ``segmentation_balance`` says.
        yaw_weight: of the yaw-bin term (:func:`~scenegrasp.losses.yaw_bins.yaw_bin_loss`; only
            for a network with ``yaw_bins > 0``, 0 otherwise).
    """

    heatmap_weight: float = 100.0
    heatmap_loss: str = "mse"
    embedding_weight: float = 0.1
    pose_weight: float = 0.1
    segmentation_weight: float = 1.0
    segmentation_balance: str = "pixel"
    depth_weight: float = 1.0
    depth_beta: float = 1.0
    depth_min: float = 0.0
    ignore_index: int = -100
    nocs_weight: float = 3.0
    cell_class_weight: float = 1.0
    yaw_weight: float = 1.0

    def __post_init__(self) -> None:
        weights = (
            "heatmap_weight",
            "embedding_weight",
            "pose_weight",
            "segmentation_weight",
            "depth_weight",
            "depth_min",
            "nocs_weight",
            "cell_class_weight",
            "yaw_weight",
        )
        require_numbers(self, "loss", weights, minimum=0)
        require_numbers(self, "loss", ("depth_beta",), above=0)
        require_choice(self, "loss", "heatmap_loss", HEATMAP_LOSSES)
        require_choice(self, "loss", "segmentation_balance", SEGMENTATION_BALANCES)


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


def heatmap_focal_loss(logits: Tensor, target: Tensor, alpha: float = 2.0,
                       beta: float = 4.0) -> Tensor:  # fmt: skip
    """CenterNet's penalty-reduced focal loss of (B, 1, H, W) heatmap logits.

    Pixels where the Gaussian target is 1 (each instance's peak pixel) are positives; every
    other pixel is a negative whose weight ``(1 - target)^beta`` fades near a centre. The sum is
    divided by the number of positives (at least 1), so each object weighs the same whatever its
    size, and a peak is pushed all the way to 1 instead of the MSE's few-pixel compromise.
    Computed from the logits (``logsigmoid``): finite at any logit.
    """
    t = target.to(logits.dtype)
    positive = t >= 1.0 - 1e-6
    p = torch.sigmoid(logits)
    pos = (1.0 - p).pow(alpha) * F.logsigmoid(logits)
    neg = (1.0 - t).pow(beta) * p.pow(alpha) * F.logsigmoid(-logits)
    total = torch.where(positive, pos, neg).sum()
    return -total / positive.sum().to(logits.dtype).clamp_min(1.0)


def segmentation_loss(logits: Tensor, labels: Tensor, ignore_index: int = -100,
                      balance: str = "pixel") -> Tensor:  # fmt: skip
    """Cross-entropy of (B, K, H, W) logits against (B, H, W) int64 class ids.

    ``balance="pixel"``: the mean over pixels. ``"class"``: the mean over the classes present of
    each class's pixel mean, so that objects (a few % of the pixels) are not outweighed by the
    background. 0 when every pixel is ``ignore_index``.
    """
    valid = labels != ignore_index
    if not bool(valid.any()):
        return logits.sum() * 0.0
    if balance == "pixel":
        return F.cross_entropy(logits, labels.long(), ignore_index=ignore_index)
    per_pixel = F.cross_entropy(logits, labels.long(), ignore_index=ignore_index,
                                reduction="none")[valid]  # fmt: skip
    classes = labels[valid].long()
    sums = torch.zeros(logits.shape[1], dtype=per_pixel.dtype, device=logits.device)
    counts = torch.zeros_like(sums)
    sums.index_add_(0, classes, per_pixel)
    counts.index_add_(0, classes, torch.ones_like(per_pixel))
    present = counts > 0
    return (sums[present] / counts[present]).mean()


def nocs_loss(outputs: Mapping[str, Tensor], batch: Mapping[str, Tensor]) -> Tensor:
    """Mean L1 of the (B, 3, H, W) ``nocs`` output on the batch's ``nocs_mask`` pixels; 0 for a
    network without a NOCS head or a batch without such pixels."""
    if "nocs" not in outputs:
        return outputs["pose"].sum() * 0.0
    mask = batch["nocs_mask"].bool()[:, None].expand_as(outputs["nocs"])
    diff = torch.where(mask, (outputs["nocs"] - batch["nocs"].to(outputs["nocs"].dtype)).abs(),
                       torch.zeros_like(outputs["nocs"]))  # fmt: skip
    return diff.sum() / mask.sum().to(diff.dtype).clamp_min(1.0)


def cell_class_loss(outputs: Mapping[str, Tensor], labels: Tensor, stride: int = CELL_STRIDE,
                    ignore_index: int = -100, balance: str = "pixel") -> Tensor:  # fmt: skip
    """Cross-entropy of the (B, K, h, w) ``cell_class`` logits against the class of each cell's
    centre pixel in the full-resolution (B, H, W) ``labels`` (what decoding reads at a peak's
    cell); 0 for a network without a cell class head."""
    if "cell_class" not in outputs:
        return outputs["pose"].sum() * 0.0
    logits = outputs["cell_class"]
    h, w = logits.shape[-2:]
    centre = labels[:, stride // 2 :: stride, stride // 2 :: stride][:, :h, :w]
    if centre.shape[-2:] != (h, w):
        raise ValueError(
            f"cell_class logits {tuple(logits.shape)} do not fit the {tuple(labels.shape)} "
            f"segmentation labels at stride {stride}"
        )
    return segmentation_loss(logits, centre, ignore_index, balance)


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


def pose_pairs(
    pose_output: Tensor,
    pose_targets: Tensor,
    field_mask: Tensor,
    representation: str = "9d",
    anchor: PoseAnchor | None = None,
    stride: int = CELL_STRIDE,
    cell_class: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """The pose channels and their targets at the ``field_mask`` cells, in the network's encoding.

    Args:
        pose_output: (B, R + 4, h, w) the network's pose map.
        pose_targets: (B, 13, h, w) absolute targets ``[R row-major 9 | t 3 | s 1]``.
        field_mask: (B, h, w) bool.
        anchor: the input depth and intrinsics for an ``"anchored"`` network; ``None``: the
            channels are absolute (the paper's).
        cell_class: (B, h, w) int64 the class of each cell's owner (with ``anchor.scale_prior``).

    Returns:
        (N, R + 4) predictions and (N, R + 4) targets of the N masked cells.
    """
    target = encode_pose_target(pose_targets.to(pose_output.dtype), representation)
    if target.shape != pose_output.shape:
        raise ValueError(
            f"pose output {tuple(pose_output.shape)} does not fit the {representation!r} "
            f"targets {tuple(target.shape)}"
        )
    cells = field_mask.bool().nonzero()
    b, i, j = cells.unbind(-1)
    pred = pose_output.permute(0, 2, 3, 1)[b, i, j]
    if anchor is None:
        return pred, target.permute(0, 2, 3, 1)[b, i, j]
    classes = None if cell_class is None else cell_class[b, i, j]
    with torch.no_grad():
        anchored = anchored_targets_at(pose_targets, cells, anchor, stride, representation,
                                       classes)  # fmt: skip
    return pred, anchored.to(pred.dtype)


def owner_classes(instance_map: Tensor, gt_class_id: Tensor) -> Tensor:
    """(B, h, w) the class id of each cell's owner (0 for cells without one), from the batch's
    ``instance_map`` (B, h, w) rows into ``gt_class_id`` (B, M)."""
    rows = instance_map.long().clamp_min(0)
    classes = torch.gather(gt_class_id.long(), 1, rows.flatten(1)).view_as(rows)
    return torch.where(instance_map >= 0, classes, torch.zeros_like(classes))


def _pair_l1(pred: Tensor, target: Tensor) -> Tensor:
    """Mean ``|pred - target|`` over (N, C) pairs; exactly 0 (no gradient) for N = 0."""
    if pred.shape[0] == 0:
        return pred.sum() * 0.0
    return (pred - target).abs().mean()


def scene_loss(
    outputs: Mapping[str, Tensor],
    batch: Mapping[str, Tensor],
    config: SceneLossConfig | None = None,
    representation: str = "9d",
    pose_encoding: str = "absolute",
    scale_prior: Tensor | None = None,
) -> dict[str, Tensor]:
    """The stage-2 loss of one batch.

    Args:
        outputs: :class:`~scenegrasp.models.scene_net.network.SceneGraspNet` outputs
            (``heatmap`` (B, 1, H, W), ``segmentation`` (B, K, H, W), ``depth`` (B, 1, H, W),
            ``embedding`` (B, E, h, w), ``pose`` (B, R + 4, h, w)).
        batch: :class:`~scenegrasp.data.scene_data.SceneDataModule` batch keys ``heatmap``,
            ``segmentation``, ``depth_target``, ``embedding``, ``pose``, ``field_mask``,
            ``embedding_mask``, and for ``pose_encoding="anchored"`` the input ``depth`` and
            ``intrinsics``.
        config: the weights (default :class:`SceneLossConfig`).
        representation: the network's rotation representation (``"9d"`` / ``"6d"``).
        pose_encoding: the network's pose channels (``"absolute"`` / ``"anchored"``).
        scale_prior: (num_classes,) an anchored network's scale references per class (its
            ``scale_prior`` buffer); needs the batch's ``instance_map`` and ``gt_class_id``.

    Returns:
        ``"loss"`` (the weighted sum, with its graph), the weighted terms of
        :data:`LOSS_TERMS` (with graphs; they sum to ``"loss"``) and the unweighted pose parts
        ``"pose_rotation"``, ``"pose_translation"``, ``"pose_scale"`` (detached diagnostics, in
        the encoding's units).
    """
    cfg = config if config is not None else SceneLossConfig()
    anchor, cell_class = None, None
    if check_pose_encoding(pose_encoding) == "anchored":
        anchor = anchor_for(pose_encoding, batch["depth"], batch["intrinsics"], scale_prior)
        if scale_prior is not None:
            cell_class = owner_classes(batch["instance_map"], batch["gt_class_id"])
    pred, target = pose_pairs(
        outputs["pose"], batch["pose"], batch["field_mask"], representation, anchor,
        cell_class=cell_class,
    )  # fmt: skip
    terms = {
        "loss_heatmap": cfg.heatmap_weight
        * (
            heatmap_focal_loss(outputs["heatmap_logits"], batch["heatmap"])
            if cfg.heatmap_loss == "focal"
            else heatmap_loss(outputs["heatmap"], batch["heatmap"])
        ),
        "loss_embedding": cfg.embedding_weight
        * masked_l1(
            outputs["embedding"],
            batch["embedding"].to(outputs["embedding"].dtype),
            batch["embedding_mask"].bool(),
        ),
        "loss_pose": cfg.pose_weight * _pair_l1(pred, target),
        "loss_segmentation": cfg.segmentation_weight
        * segmentation_loss(
            outputs["segmentation"],
            batch["segmentation"],
            cfg.ignore_index,
            cfg.segmentation_balance,
        ),
        "loss_depth": cfg.depth_weight
        * depth_loss(outputs["depth"], batch["depth_target"], cfg.depth_beta, cfg.depth_min),
        "loss_nocs": cfg.nocs_weight * nocs_loss(outputs, batch),
        "loss_cell_class": cfg.cell_class_weight
        * cell_class_loss(
            outputs, batch["segmentation"], CELL_STRIDE, cfg.ignore_index, cfg.segmentation_balance
        ),
        "loss_yaw": cfg.yaw_weight * yaw_bin_loss(outputs, batch),
    }
    result: dict[str, Tensor] = {"loss": torch.stack(list(terms.values())).sum(), **terms}
    r = target.shape[1] - 4
    with torch.no_grad():
        pred = pred.detach()
        for name, sl in (("rotation", slice(0, r)), ("translation", slice(r, r + 3)),
                         ("scale", slice(r + 3, r + 4))):  # fmt: skip
            result[f"pose_{name}"] = _pair_l1(pred[:, sl], target[:, sl])
    return result
