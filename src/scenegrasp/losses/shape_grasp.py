"""Stage-1 loss of the scale-based shape-grasp auto-encoder (paper section III-A, REFERENCE 4).

The loss, term by term: docs/stage1.md#the-shape-grasp-loss.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from scenegrasp.geometry.grasp_torch import grasp_keypoints, symmetric_control_points
from scenegrasp.gripper import PandaGripper
from scenegrasp.losses.chamfer import ChamferTerms, chamfer_terms, gather_points
from scenegrasp.losses.shape_grasp_inputs import (
    _GRASP_HEADS,
    LOSS_BATCH_KEYS,
    validate_shape_grasp_inputs,
)
from scenegrasp.utils.fields import require_bool, require_choice, require_numbers

if TYPE_CHECKING:
    from scenegrasp.models.shape_grasp_ae import ShapeGraspOutput


_PAIRINGS = ("pred_to_gt", "gt_to_pred")


_GT_CONTACTS = ("gt", "pred")


_BOOL_FIELDS = (
    "gate",
    "baseline_sign_invariant",
    "detach_contact",
    "weight_6dof_by_gs",
    "check_inputs",
)


@dataclass(frozen=True)
class ShapeGraspLossConfig:
    """Weights, thresholds and switches of the stage-1 loss (defaults: the public values).

    Attributes:
        lambda_shape, lambda_grasp: weights of the mean Chamfer distance and of ``L_grasp``.
        lambda_gs, lambda_width, lambda_6dof, lambda_baseline: weights inside ``L_grasp``.
        theta_chamfer: gate threshold on the per-sample squared Chamfer distance (canonical).
        gate: False trains the grasp terms from the first step (ablation).
        nn_radius: label-transfer radius, Euclidean, canonical units.
        top_k: ``None`` (default): ``L_gs`` is the mean BCE over all valid pairs; an int: the
            mean of the ``top_k`` largest BCE values per sample and direction (the paper's).
        pos_weight: weight of the positive term of the BCE (``None``: 1).
        d0: gripper base -> finger-pad centre (m), used in eq. 1 for the keypoints.
        max_width: the gripper's maximum opening (m); GT widths outside [0, max_width] are
            rejected as a units check.
        n_width_bins: number of width bins the decoder predicts.
        width_bin_weights: optional per-bin weights of the width CE (the public code weights its
            bins); ``None`` = unweighted. Per pair the loss is ``weight[y] * CE``, averaged over
            the sample's pairs.
        baseline_sign_invariant: take the 6-DoF minimum over the sign of the predicted baseline
            (REFERENCE 4 / public code). Off by default: our labels always carry ``b = -n``
            (pointing into the object from the contact), so the sign is learnable and eq. 1
            then places the decoded grasp on the object; with the minimum, a network may learn
            ``-b`` and eq. 1 puts the grasp outside. Turn it on for label sets whose baseline
            sign is arbitrary.
        gt_contact: ``"gt"``: the GT grasp sits on the GT point; ``"pred"``: on the predicted point
            (the public code), so the 6-DoF term measures orientation only.
        detach_contact: stop the 6-DoF gradient at the predicted point positions, so the grasp
            terms never move the shape (the shape is the Chamfer term's job; public code too).
        weight_6dof_by_gs: multiply each pair's keypoint distance by the predicted gs
            (Contact-GraspNet / public code). Not in the paper; off by default.
        pairing: which positive pairs feed ``L_gw`` and ``L_6dof`` (module docstring).
        check_inputs: validate shapes, dtypes and finiteness (one host sync per call).
    """

    lambda_shape: float = 0.8
    lambda_grasp: float = 0.2e-2
    lambda_gs: float = 1.0
    lambda_width: float = 1.0
    lambda_6dof: float = 10.0
    lambda_baseline: float = 1.0
    theta_chamfer: float = 0.0028
    gate: bool = True
    nn_radius: float = 0.1
    top_k: int | None = None
    pos_weight: float | None = None
    d0: float = PandaGripper.d0
    max_width: float = PandaGripper.max_width
    n_width_bins: int = PandaGripper.n_width_bins
    width_bin_weights: tuple[float, ...] | None = None
    baseline_sign_invariant: bool = False
    gt_contact: str = "gt"
    detach_contact: bool = True
    weight_6dof_by_gs: bool = False
    pairing: str = "pred_to_gt"
    check_inputs: bool = True

    def __post_init__(self) -> None:
        lambdas = ("lambda_shape", "lambda_grasp", "lambda_gs", "lambda_width", "lambda_6dof",
                   "lambda_baseline")  # fmt: skip
        require_numbers(self, "", lambdas, minimum=0)
        require_numbers(self, "", ("theta_chamfer", "nn_radius", "d0", "max_width"), above=0)
        require_numbers(self, "", ("top_k",), integer=True, minimum=1, optional=True)
        require_numbers(self, "", ("n_width_bins",), integer=True, minimum=1)
        require_numbers(self, "", ("pos_weight",), above=0, optional=True)
        require_bool(self, "", _BOOL_FIELDS)
        require_choice(self, "", "pairing", _PAIRINGS)
        require_choice(self, "", "gt_contact", _GT_CONTACTS)
        if self.width_bin_weights is not None:
            # Hydra hands lists over as ListConfig: store a plain tuple so the config stays hashable.
            weights = tuple(float(w) for w in self.width_bin_weights)
            if len(weights) != self.n_width_bins:
                raise ValueError(
                    f"width_bin_weights needs one weight per bin ({self.n_width_bins}), "
                    f"got {len(weights)}"
                )
            if any(not (0.0 <= w < float("inf")) for w in weights) or sum(weights) <= 0.0:
                raise ValueError(
                    f"width_bin_weights must be finite, >= 0 and not all 0, got {weights}"
                )
            object.__setattr__(self, "width_bin_weights", weights)

    @property
    def gripper(self) -> PandaGripper:
        """The gripper whose keypoints the 6-DoF term uses, with this config's d0 and widths."""
        return PandaGripper(d0=self.d0, max_width=self.max_width, n_width_bins=self.n_width_bins)


def masked_mean(values: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """Per-row mean of ``values`` (B, L) over ``mask`` (B, L) bool.

    Returns (mean (B,), defined (B,) bool); rows without a True entry have mean 0. Masked-out
    entries are dropped with ``torch.where`` (not multiplied by 0), so a NaN there cannot leak into
    the value or the gradient.
    """
    n = mask.sum(dim=1)
    total = torch.where(mask, values, torch.zeros_like(values)).sum(dim=1)
    return total / n.clamp(min=1).to(values.dtype), n > 0


def masked_topk_mean(values: Tensor, mask: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """Per-row mean of the ``k`` largest ``values`` (B, L) among the True entries of ``mask``.

    k is capped by each row's number of valid entries. Returns (mean (B,), defined (B,) bool).
    """
    k_eff = min(k, values.shape[1])
    filled = torch.where(mask, values, torch.full_like(values, float("-inf")))
    top, pos = filled.topk(k_eff, dim=1, sorted=False)
    return masked_mean(top, mask.gather(1, pos))


def mean_over_defined(values: Tensor, defined: Tensor) -> Tensor:
    """Mean of ``values`` (B,) over the ``defined`` (B,) entries; 0 (graph kept) when none."""
    total = torch.where(defined, values, torch.zeros_like(values)).sum()
    return total / defined.sum().clamp(min=1).to(values.dtype)


def grasp_keypoint_distance(
    pred_contact: Tensor,
    pred_approach: Tensor,
    pred_baseline: Tensor,
    gt_contact: Tensor,
    gt_approach: Tensor,
    gt_baseline: Tensor,
    width: Tensor,
    d0: float = PandaGripper.d0,
    gripper: PandaGripper | None = None,
    baseline_sign_invariant: bool = True,
    symmetric: bool = True,
) -> Tensor:
    """Keypoint distance of the 6-DoF loss: mean L2 over the 5 gripper keypoints, minimised over
    the gripper symmetry and the sign of the predicted baseline.

    Args:
        pred_contact, pred_approach, pred_baseline: (*B, 3) the predicted grasp; contacts in
            METRES (canonical point times the sample's scale) so that they are commensurate with
            the metric width and d0. Directions are used as given (unit, a perpendicular to b).
        gt_contact, gt_approach, gt_baseline: (*B, 3) the GT grasp, same conventions.
        width: (*B,) metres, used for BOTH grasps. We use the GT width of the paired point: the
            decoded width (centre of the arg-max bin) is piecewise constant, so it would carry no
            gradient, and it would make the 6-DoF term also pay for width errors that ``L_gw``
            already supervises; with the GT width this term measures pose only.
        d0, gripper: eq. 1's base-to-pad distance and the keypoint heights.
        baseline_sign_invariant, symmetric: which alternatives enter the minimum (below).
    Returns:
        (*B,) distances in metres.

    The alternatives. Eq. 1 builds the grasp with contact ``p`` on the finger at ``-x``::

        centre c = p + (w/2) b,   R = [b, a x b, a],   fingers at p and p + w b.

    * Symmetric twin (``symmetric``): the gripper is unchanged by a 180 deg turn about ``a``, which
      maps R to [-b, -(a x b), a] and swaps the fingers; the GT keypoints with the fingers swapped
      (:func:`symmetric_control_points`) are the same physical grasp. It is the GT grasp seen from
      its OTHER contact: (p + w b, a, -b) has centre (p + w b) - (w/2) b = c.
    * Flipped predicted baseline (``baseline_sign_invariant``): the prediction with ``b -> -b`` at
      the SAME predicted point, rebuilt with eq. 1: ``(p, a, -b)`` has centre ``p - (w/2) b`` (NOT
      ``c`` with a flipped rotation), fingers at ``p - w b`` and ``p``; ``p`` is now read as the
      contact on the ``+x`` side of the grasp whose baseline is ``b``. Its keypoints are the
      finger-swapped original keypoints shifted by ``-w b``. So a prediction whose baseline points
      out of the object instead of into it (``b_hat = -b*`` at ``p_hat = p*``) costs nothing: the
      sign of b is not supervised, and whoever turns predictions into grasp poses has to choose it
      (e.g. the sign that puts the grasp centre inside the predicted shape). False makes the
      prediction's sign matter (the public code's ``treat_flippped_bd_as_bad``).

    Combined, the minimum runs over {pred, pred flipped} x {gt, gt swapped} (4 distances).
    """
    gripper = gripper if gripper is not None else PandaGripper(d0=d0)

    def keypoints(p: Tensor, a: Tensor, b: Tensor) -> Tensor:
        return grasp_keypoints(p, a, b, width, d0=d0, gripper=gripper, orthonormalize=False)

    gt_kp = keypoints(gt_contact, gt_approach, gt_baseline)
    gt_sets = [gt_kp, symmetric_control_points(gt_kp)] if symmetric else [gt_kp]
    pred_sets = [keypoints(pred_contact, pred_approach, pred_baseline)]
    if baseline_sign_invariant:
        pred_sets.append(keypoints(pred_contact, pred_approach, -pred_baseline))
    dists = [
        torch.linalg.vector_norm(p - g, dim=-1).mean(dim=-1) for p in pred_sets for g in gt_sets
    ]
    return torch.stack(dists, dim=0).amin(dim=0)


@dataclass
class ShapeGraspLossOutput:
    """The loss and its parts. Scalars unless noted; all keep their graph.

    Attributes:
        loss: the total L.
        loss_shape: mean Chamfer distance over the batch.
        loss_grasp: ``L_grasp`` (before ``lambda_grasp``).
        loss_gs, loss_width, loss_6dof, loss_baseline: its parts (before their lambdas; 6-DoF in
            metres).
        chamfer: (B,) per-sample Chamfer distance.
        gate: (B,) bool, samples whose grasp terms counted.
    """

    loss: Tensor
    loss_shape: Tensor
    loss_grasp: Tensor
    loss_gs: Tensor
    loss_width: Tensor
    loss_6dof: Tensor
    loss_baseline: Tensor
    chamfer: Tensor
    gate: Tensor

    def log_dict(self) -> dict[str, Tensor]:
        """Detached scalars to log (the caller adds the ``split/`` prefix)."""
        return {
            "loss": self.loss.detach(),
            "loss_shape": self.loss_shape.detach(),
            "loss_grasp": self.loss_grasp.detach(),
            "loss_gs": self.loss_gs.detach(),
            "loss_width": self.loss_width.detach(),
            "loss_6dof": self.loss_6dof.detach(),
            "loss_baseline": self.loss_baseline.detach(),
            "gate_fraction": self.gate.float().mean(),
        }


def _grasp_terms(
    output: Any,
    batch: Mapping[str, Tensor],
    terms: ChamferTerms,
    sel: Tensor,
    cfg: ShapeGraspLossConfig,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """(L_gs, L_gw, L_6dof, L_b) over the selected samples ``sel`` (int64 indices into B)."""

    def pick(t: Tensor) -> Tensor:
        return t.index_select(0, sel)

    logit, width_logits = pick(output.grasp_logit), pick(output.width_logits)
    p_hat, a_hat, b_hat = pick(output.points), pick(output.approach), pick(output.baseline)
    gt_p, gt_gs = pick(batch["gt_points"]), pick(batch["gt_success"]).to(logit.dtype)
    gt_a, gt_b = pick(batch["gt_approach"]), pick(batch["gt_baseline"])
    gt_w, gt_bin = pick(batch["gt_width"]).to(logit.dtype), pick(batch["gt_width_bin"]).long()
    scale = pick(batch["scale"]).to(logit.dtype)
    r2 = cfg.nn_radius**2
    idx_pg, valid_pg = pick(terms.idx_xy), pick(terms.dist2_xy).detach() < r2  # (B', N)
    idx_gp, valid_gp = pick(terms.idx_yx), pick(terms.dist2_yx).detach() < r2  # (B', M)

    # L_gs: BCE (all pairs or top-k), predicted -> GT and GT -> predicted.
    pos_weight = None if cfg.pos_weight is None else logit.new_tensor(cfg.pos_weight)
    bce_pg = F.binary_cross_entropy_with_logits(
        logit, gather_points(gt_gs, idx_pg), reduction="none", pos_weight=pos_weight
    )
    bce_gp = F.binary_cross_entropy_with_logits(
        gather_points(logit, idx_gp), gt_gs, reduction="none", pos_weight=pos_weight
    )
    if cfg.top_k is None:
        gs1, def1 = masked_mean(bce_pg, valid_pg)
        gs2, def2 = masked_mean(bce_gp, valid_gp)
    else:
        gs1, def1 = masked_topk_mean(bce_pg, valid_pg, cfg.top_k)
        gs2, def2 = masked_topk_mean(bce_gp, valid_gp, cfg.top_k)
    # An undefined direction has value 0; average the directions that exist.
    gs_sample = (gs1 + gs2) / (def1.to(gs1.dtype) + def2.to(gs1.dtype)).clamp(min=1)
    loss_gs = mean_over_defined(gs_sample, def1 | def2)

    # Positive pairs: predicted-side and GT-side tensors on a common (B', L) pair axis.
    gt_pos = (gt_gs > 0.5) & (gt_bin >= 0)
    if cfg.pairing == "pred_to_gt":
        mask = valid_pg & gather_points(gt_pos, idx_pg)
        pred_wl, pred_logit, pred_p, pred_a, pred_b = width_logits, logit, p_hat, a_hat, b_hat
        g = [gather_points(t, idx_pg) for t in (gt_p, gt_a, gt_b, gt_w, gt_bin)]
    else:
        mask = valid_gp & gt_pos
        pred_wl, pred_logit, pred_p, pred_a, pred_b = (
            gather_points(t, idx_gp) for t in (width_logits, logit, p_hat, a_hat, b_hat)
        )
        g = [gt_p, gt_a, gt_b, gt_w, gt_bin]
    pair_p, pair_a, pair_b, pair_w, pair_bin = g

    # L_gw: CE over the width bins against the GT bin.
    weight = (
        None
        if cfg.width_bin_weights is None
        else torch.tensor(cfg.width_bin_weights, dtype=pred_wl.dtype, device=pred_wl.device)
    )
    ce = F.cross_entropy(
        pred_wl.flatten(0, 1), pair_bin.clamp(min=0).flatten(), weight=weight, reduction="none"
    ).view(mask.shape)
    gw_sample, gw_def = masked_mean(ce, mask)
    loss_width = mean_over_defined(gw_sample, gw_def)

    # L_6dof: keypoint distance in metres.
    s = scale[:, None, None]
    contact = pred_p.detach() if cfg.detach_contact else pred_p
    gt_contact = pair_p if cfg.gt_contact == "gt" else pred_p.detach()
    dist = grasp_keypoint_distance(
        contact * s,
        pred_a,
        pred_b,
        gt_contact * s,
        pair_a.to(pred_a.dtype),
        pair_b.to(pred_b.dtype),
        pair_w,
        d0=cfg.d0,
        gripper=cfg.gripper,
        baseline_sign_invariant=cfg.baseline_sign_invariant,
    )
    if cfg.weight_6dof_by_gs:
        dist = dist * torch.sigmoid(pred_logit)
    six_sample, six_def = masked_mean(dist, mask)
    loss_6dof = mean_over_defined(six_sample, six_def)

    # L_b: the baseline's direction, sign included.
    cos_b = F.cosine_similarity(pred_b, pair_b.to(pred_b.dtype), dim=-1, eps=1e-8)
    b_sample, b_def = masked_mean(1.0 - cos_b, mask)
    loss_baseline = mean_over_defined(b_sample, b_def)
    return loss_gs, loss_width, loss_6dof, loss_baseline


def shape_grasp_loss(
    output: ShapeGraspOutput,
    batch: Mapping[str, Tensor],
    config: ShapeGraspLossConfig | None = None,
) -> ShapeGraspLossOutput:
    """The stage-1 loss (module docstring).

    Args:
        output: the decoder's prediction: any object with ``points`` (B, N, 3), ``grasp_logit``
            (B, N), ``width_logits`` (B, N, n_width_bins), ``baseline`` and ``approach`` (B, N, 3),
            e.g. :class:`scenegrasp.models.shape_grasp_ae.ShapeGraspOutput`.
        batch: dict with ``scale`` (B,), ``gt_points`` (B, M, 3), ``gt_success`` (B, M),
            ``gt_approach`` and ``gt_baseline`` (B, M, 3), ``gt_width`` (B, M) metres,
            ``gt_width_bin`` (B, M) int64 (-1 = no contact). Other keys are ignored.
        config: weights and switches; defaults to :class:`ShapeGraspLossConfig`.
    """
    cfg = config if config is not None else ShapeGraspLossConfig()
    if cfg.check_inputs:
        validate_shape_grasp_inputs(
            output,
            batch,
            batch_keys=LOSS_BATCH_KEYS,
            n_width_bins=cfg.n_width_bins,
            max_width=cfg.max_width,
        )
    terms = chamfer_terms(output.points, batch["gt_points"].to(output.points.dtype))
    chamfer = terms.chamfer
    loss_shape = chamfer.mean()
    if cfg.gate:
        gate = chamfer.detach() < cfg.theta_chamfer
    else:
        gate = torch.ones_like(chamfer, dtype=torch.bool)
    sel = gate.nonzero().squeeze(1)
    if sel.numel() == 0:
        # Exactly 0 but attached to the grasp heads (a sum over an empty slice).
        zero = sum(
            (getattr(output, k)[:0].sum() for k in _GRASP_HEADS),
            start=loss_shape.new_zeros(()),
        )
        loss_gs = loss_width = loss_6dof = loss_baseline = zero
    else:
        loss_gs, loss_width, loss_6dof, loss_baseline = _grasp_terms(output, batch, terms, sel, cfg)
    loss_grasp = (
        cfg.lambda_gs * loss_gs
        + cfg.lambda_width * loss_width
        + cfg.lambda_6dof * loss_6dof
        + cfg.lambda_baseline * loss_baseline
    )
    loss = cfg.lambda_shape * loss_shape + cfg.lambda_grasp * loss_grasp
    return ShapeGraspLossOutput(
        loss=loss,
        loss_shape=loss_shape,
        loss_grasp=loss_grasp,
        loss_gs=loss_gs,
        loss_width=loss_width,
        loss_6dof=loss_6dof,
        loss_baseline=loss_baseline,
        chamfer=chamfer,
        gate=gate,
    )


class ShapeGraspLoss(nn.Module):
    """:func:`shape_grasp_loss` with its config held, for Hydra instantiation.

    ``ShapeGraspLoss(theta_chamfer=0.003)`` or ``ShapeGraspLoss(config=ShapeGraspLossConfig(...))``.
    """

    def __init__(self, config: ShapeGraspLossConfig | None = None, **overrides: Any) -> None:
        super().__init__()
        if config is not None and overrides:
            raise ValueError("pass either config or keyword overrides, not both")
        self.config = config if config is not None else ShapeGraspLossConfig(**overrides)

    def forward(
        self, output: ShapeGraspOutput, batch: Mapping[str, Tensor]
    ) -> ShapeGraspLossOutput:
        return shape_grasp_loss(output, batch, self.config)
