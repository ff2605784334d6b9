"""Stage-1 metrics: shape (Chamfer) and dense grasp quality of the shape-grasp auto-encoder.

Functional core (plain functions on tensors, called by the Metric classes and by tests):

* :func:`chamfer_metrics` -> per-sample ``chamfer`` and ``chamfer_cm``.
* :func:`dense_grasp_stats` -> what one batch contributes to the grasp metrics.
* :func:`summarize_chamfer`, :func:`summarize_dense_grasps` -> the final numbers from the
  concatenated per-sample / per-point values.

The Metric classes (:class:`ChamferMetric`, :class:`ShapeGraspMetric`) only append those values to
list states reduced with ``"cat"`` (DDP-safe: every rank ends up with all samples) and
``compute()`` calls the summaries, so the result does not depend on how the data was split into
batches or processes.

Keys (each also as ``f"{key}/{category_name}"`` for every category present; the caller prefixes
``split/``). The plain key pools all samples (or points) of all categories, it is not a mean of
the per-category values:

* ``chamfer``: squared-distance bidirectional Chamfer distance in canonical units (the loss's
  quantity, :mod:`scenegrasp.losses.chamfer`), mean over samples.
* ``chamfer_cm``: the same NN pairs on the METRIC clouds (canonical points times the sample's
  scale): the mean of the two directional mean EUCLIDEAN distances, in cm. The paper's table is
  labelled "Chamfer (1e-2 m)", a length, and the text reads its average as a Euclidean error in
  cm; a squared distance cannot be in metres, so this is the unit-consistent reading. Caveat for
  comparisons: the paper's numbers (0.09-0.41) look like ``100 x chamfer`` (canonical, squared),
  the convention of the DeformNet/CenterSnap tables it copies, which is why ``chamfer`` is kept
  as well: ``100 * chamfer`` is the number to put next to that table.
* ``gs_ap``: average precision (step-wise, torchmetrics ``binary_average_precision``) of the
  predicted grasp-success probability of the decoded points against the label of their nearest GT
  point within ``nn_radius`` (points without one are left out), over all points of the group.
  NaN when the group has no positive label.
* ``gs_ap_object``: the mean over objects (samples) of each object's own AP over its points:
  does the score rank an object's graspable points above its other points? Objects without a
  positive label are left out; NaN when none has one.
* ``gs_ece`` / ``gs_brier``: calibration of the probabilities on the same points: the expected
  calibration error over 15 equal-width probability bins, and the mean squared error.
* ``gs_acc``: accuracy of ``prob > gs_threshold`` on the same points; ``gs_acc_all_negative``
  beside it is what "no point is graspable" scores (one minus the positive rate).
* ``width_acc`` / ``width_acc_1bin``: on decoded points whose transferred label is a GT positive
  (``gt_success = 1`` and ``gt_width_bin >= 0``): arg-max bin == GT bin / within one bin.
* ``approach_err_deg``: on the same points, mean angle (degrees) between the predicted approach
  and the GT approach of the paired point.
* ``baseline_err_deg``: the same for the baseline, sign included (a baseline pointing out of the
  object is 180 deg off: eq. 1 then puts the grasp outside it).

Accuracies and the angle errors pool the points of the group (micro average).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.functional.classification import binary_average_precision
from torchmetrics.utilities import dim_zero_cat

from scenegrasp.losses.chamfer import (
    ChamferTerms,
    chamfer_terms,
    gather_points,
    radius_nearest_neighbours,
)
from scenegrasp.losses.shape_grasp import validate_shape_grasp_inputs
from scenegrasp.objects.categories import ID_TO_CATEGORY

if TYPE_CHECKING:
    from scenegrasp.models.shape_grasp_ae import ShapeGraspOutput

CHAMFER_KEYS = ("chamfer", "chamfer_cm")
GRASP_KEYS = (
    "gs_ap",
    "gs_ap_object",
    "gs_ece",
    "gs_brier",
    "gs_acc",
    "gs_acc_all_negative",
    "width_acc",
    "width_acc_1bin",
    "approach_err_deg",
    "baseline_err_deg",
)
ECE_BINS = 15

_GRASP_BATCH_KEYS = (
    "scale",
    "category",
    "gt_points",
    "gt_success",
    "gt_approach",
    "gt_baseline",
    "gt_width_bin",
)


def category_name(category_id: int) -> str:
    """NOCS id -> category name (``class_<id>`` for an id outside the table)."""
    cat = ID_TO_CATEGORY.get(int(category_id))
    return cat.name if cat is not None else f"class_{int(category_id)}"


# --------------------------------------------------------------------------------------------
# Functional core


@torch.no_grad()
def chamfer_metrics(
    pred_points: Tensor, gt_points: Tensor, scale: Tensor, terms: ChamferTerms | None = None
) -> tuple[Tensor, Tensor]:
    """Per-sample Chamfer distances.

    Args:
        pred_points: (B, N, 3), gt_points: (B, M, 3), canonical; scale: (B,) metres.
    Returns:
        chamfer (B,): canonical, squared distances, the two directional means summed;
        chamfer_cm (B,): mean of the two directional mean Euclidean distances of the scaled
        clouds, cm. Scaling both clouds by s keeps every nearest neighbour and multiplies every
        distance by s, so this is ``100 * s * (mean sqrt d_xy + mean sqrt d_yx) / 2`` of the
        canonical search (tested against the direct computation).
        ``terms``: the nearest neighbours of (pred_points, gt_points), when already computed.
    """
    if terms is None:
        terms = chamfer_terms(pred_points, gt_points.to(pred_points.dtype))
    euclid = 0.5 * (terms.dist2_xy.sqrt().mean(dim=1) + terms.dist2_yx.sqrt().mean(dim=1))
    return terms.chamfer, 100.0 * scale.to(euclid.dtype) * euclid


def approach_angle_deg(pred: Tensor, gt: Tensor) -> Tensor:
    """Angle in degrees between direction vectors (*B, 3) (atan2 form: accurate near 0 and 180)."""
    cross = torch.linalg.vector_norm(torch.cross(pred, gt, dim=-1), dim=-1)
    return torch.rad2deg(torch.atan2(cross, (pred * gt).sum(dim=-1)))


@torch.no_grad()
def dense_grasp_stats(
    output: ShapeGraspOutput,
    batch: Mapping[str, Tensor],
    nn_radius: float = 0.1,
    terms: ChamferTerms | None = None,
) -> dict[str, Tensor]:
    """What one batch contributes to the grasp metrics.

    Labels are transferred to every decoded point from its nearest GT point if that is closer than
    ``nn_radius`` (Euclidean, canonical); other points are left out.

    Args:
        output: any object with ``points``, ``grasp_logit``, ``width_logits``, ``approach``,
            ``baseline``.
        batch: ``category`` (B,), ``gt_points``, ``gt_success``, ``gt_approach``,
            ``gt_baseline``, ``gt_width_bin``.
    Returns:
        Per labelled point (P,): ``gs_prob`` float, ``gs_target`` float {0, 1},
        ``gs_category`` int64. Per sample (B,): ``width_correct``, ``width_correct_1bin``,
        ``width_count``, ``approach_err_sum``, ``baseline_err_sum`` (degrees), ``approach_count``, ``category``,
        ``object_ap`` (the sample's own AP; NaN without a positive label).
        The accuracy threshold is applied by :func:`summarize_dense_grasps`.
        ``terms``: the nearest neighbours of (output.points, gt_points), when already computed.
    """
    pred = output.points.detach()
    if terms is None:
        idx, valid = radius_nearest_neighbours(pred, batch["gt_points"].to(pred.dtype), nn_radius)
    else:
        idx, valid = terms.idx_xy, terms.dist2_xy < nn_radius**2
    category = batch["category"].long()
    prob = torch.sigmoid(output.grasp_logit.detach().float())
    target = gather_points(batch["gt_success"].float(), idx)
    gt_bin = gather_points(batch["gt_width_bin"].long(), idx)
    positive = valid & (target > 0.5) & (gt_bin >= 0)
    pred_bin = output.width_logits.detach().argmax(dim=-1)
    err = approach_angle_deg(
        output.approach.detach().float(), gather_points(batch["gt_approach"].float(), idx)
    )
    b_err = approach_angle_deg(
        output.baseline.detach().float(), gather_points(batch["gt_baseline"].float(), idx)
    )
    zero = torch.zeros_like(err)
    object_ap = torch.stack(
        [average_precision(prob[b][valid[b]], target[b][valid[b]]) for b in range(len(prob))]
    )
    return {
        "gs_prob": prob[valid],
        "gs_target": target[valid],
        "gs_category": category[:, None].expand_as(valid)[valid],
        "width_correct": (positive & (pred_bin == gt_bin)).sum(dim=1),
        "width_correct_1bin": (positive & ((pred_bin - gt_bin).abs() <= 1)).sum(dim=1),
        "width_count": positive.sum(dim=1),
        "approach_err_sum": torch.where(positive, err, zero).sum(dim=1),
        "baseline_err_sum": torch.where(positive, b_err, zero).sum(dim=1),
        "approach_count": positive.sum(dim=1),
        "category": category,
        "object_ap": object_ap.to(prob.device),
    }


def _groups(category: Tensor) -> list[tuple[str, int | None]]:
    """('', None) for all samples, then (f'/{name}', id) for every category present."""
    ids = sorted(int(c) for c in torch.unique(category).tolist()) if category.numel() else []
    return [("", None)] + [(f"/{category_name(c)}", c) for c in ids]


def _ratio(num: Tensor, den: Tensor) -> Tensor:
    num, den = num.double().sum(), den.double().sum()
    return (num / den).float() if den > 0 else torch.tensor(float("nan"))


def summarize_chamfer(chamfer: Tensor, chamfer_cm: Tensor, category: Tensor) -> dict[str, Tensor]:
    """``chamfer`` and ``chamfer_cm`` (means over samples), overall and per category.

    Args: all (S,): per-sample values and NOCS category ids of every sample seen.
    """
    out: dict[str, Tensor] = {}
    for suffix, cid in _groups(category):
        sel = torch.ones_like(category, dtype=torch.bool) if cid is None else category == cid
        for key, values in (("chamfer", chamfer), ("chamfer_cm", chamfer_cm)):
            v = values[sel]
            out[key + suffix] = (
                v.double().mean().float() if v.numel() else torch.tensor(float("nan"))
            )
    return out


def average_precision(scores: Tensor, targets: Tensor) -> Tensor:
    """Step-wise AP = sum_n (R_n - R_{n-1}) P_n over the distinct score thresholds, descending;
    NaN without a positive target (AP is undefined there, torchmetrics would return 0)."""
    if scores.numel() == 0 or not bool((targets > 0.5).any()):
        return torch.tensor(float("nan"))
    return binary_average_precision(scores.float(), (targets > 0.5).long())


def expected_calibration_error(prob: Tensor, target: Tensor, n_bins: int = ECE_BINS) -> Tensor:
    """ECE of probabilities (P,) against {0, 1} targets (P,): sum over ``n_bins`` equal-width
    bins of (points in the bin / P) x |positive rate - mean probability| in the bin; NaN if P = 0."""
    if prob.numel() == 0:
        return torch.tensor(float("nan"))
    p, t = prob.double(), (target > 0.5).double()
    bins = (p * n_bins).long().clamp(0, n_bins - 1)
    count = torch.bincount(bins, minlength=n_bins).double()
    gap = torch.bincount(bins, weights=t, minlength=n_bins) - torch.bincount(
        bins, weights=p, minlength=n_bins
    )  # per bin: sum of targets - sum of probabilities = count x (rate - mean prob)
    return (gap.abs().sum() / count.sum()).float()


def _nanmean(values: Tensor) -> Tensor:
    values = values[~torch.isnan(values)]
    return values.double().mean().float() if values.numel() else torch.tensor(float("nan"))


def summarize_dense_grasps(
    states: Mapping[str, Tensor], gs_threshold: float = 0.5
) -> dict[str, Tensor]:
    """The grasp keys, overall and per category, from the concatenated outputs of
    :func:`dense_grasp_stats` (per-point keys of length P, per-sample keys of length S)."""
    category, gs_category = states["category"], states["gs_category"]
    prob, target = states["gs_prob"], states["gs_target"]
    out: dict[str, Tensor] = {}
    for suffix, cid in _groups(category):
        if cid is None:
            s_sel = torch.ones_like(category, dtype=torch.bool)
            p_sel = torch.ones_like(gs_category, dtype=torch.bool)
        else:
            s_sel, p_sel = category == cid, gs_category == cid
        p, t = prob[p_sel], target[p_sel]
        out["gs_ap" + suffix] = average_precision(p, t)
        out["gs_ap_object" + suffix] = _nanmean(states["object_ap"][s_sel])
        out["gs_ece" + suffix] = expected_calibration_error(p, t)
        out["gs_brier" + suffix] = (
            (p.double() - (t > 0.5).double()).square().mean().float()
            if p.numel()
            else torch.tensor(float("nan"))
        )
        out["gs_acc" + suffix] = _ratio(((p > gs_threshold) == (t > 0.5)), torch.ones_like(p))
        out["gs_acc_all_negative" + suffix] = _ratio(t <= 0.5, torch.ones_like(p))
        count = states["width_count"][s_sel]
        out["width_acc" + suffix] = _ratio(states["width_correct"][s_sel], count)
        out["width_acc_1bin" + suffix] = _ratio(states["width_correct_1bin"][s_sel], count)
        out["approach_err_deg" + suffix] = _ratio(
            states["approach_err_sum"][s_sel], states["approach_count"][s_sel]
        )
        out["baseline_err_deg" + suffix] = _ratio(
            states["baseline_err_sum"][s_sel], states["approach_count"][s_sel]
        )
    return out


# --------------------------------------------------------------------------------------------
# Metric classes


class ChamferMetric(Metric):
    """Per-category Chamfer distances (``chamfer``, ``chamfer_cm``) of decoded shapes.

    ``update(pred_points (B, N, 3), gt_points (B, M, 3), scale (B,), category (B,))``; usable for
    stage 2 as well (canonical predicted shapes of detected objects against their GT shapes).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(self, check_inputs: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.check_inputs = check_inputs
        for name in ("chamfer", "chamfer_cm", "category"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(
        self, pred_points: Tensor, gt_points: Tensor, scale: Tensor, category: Tensor
    ) -> None:
        if self.check_inputs:
            validate_shape_grasp_inputs(
                _Points(pred_points),
                {"gt_points": gt_points, "scale": scale, "category": category},
                output_keys=("points",),
                batch_keys=("gt_points", "scale", "category"),
            )
        chamfer, chamfer_cm = chamfer_metrics(pred_points, gt_points, scale)
        _append(
            self, chamfer=chamfer.float(), chamfer_cm=chamfer_cm.float(), category=category.long()
        )

    def compute(self) -> dict[str, Tensor]:
        if _is_empty(self, "category"):
            return {key: torch.tensor(float("nan")) for key in CHAMFER_KEYS}
        return summarize_chamfer(*(_cat(self, k) for k in ("chamfer", "chamfer_cm", "category")))


# List states are reached through getattr: before synchronisation they are lists of tensors, after
# it one concatenated tensor.


def _append(metric: Metric, **values: Tensor) -> None:
    for name, value in values.items():
        getattr(metric, name).append(value)


def _cat(metric: Metric, name: str) -> Tensor:
    return dim_zero_cat(getattr(metric, name))


def _is_empty(metric: Metric, name: str) -> bool:
    state = getattr(metric, name)
    return len(state) == 0 if isinstance(state, list) else state.numel() == 0


class _Points:
    """Adapter so that a bare point tensor passes the prediction checks."""

    def __init__(self, points: Tensor) -> None:
        self.points = points


_GRASP_STATES = (
    "gs_prob",
    "gs_target",
    "gs_category",
    "width_correct",
    "width_correct_1bin",
    "width_count",
    "approach_err_sum",
    "baseline_err_sum",
    "approach_count",
    "category",
    "object_ap",
)


class ShapeGraspMetric(Metric):
    """All stage-1 keys (:data:`CHAMFER_KEYS` + :data:`GRASP_KEYS`, overall and per category).

    ``update(output, batch)`` with a :class:`~scenegrasp.models.shape_grasp_ae.ShapeGraspOutput`
    (or any object with its attributes) and a stage-1 batch dict. ``compute()`` returns a dict of
    scalar tensors; log it with ``self.log_dict({f"val/{k}": v ...})`` at epoch end.

    Memory: the per-point grasp-success probabilities and labels are kept (AP needs the full
    ranking): 16 bytes per labelled point, ~33 kB per object of 2048 points.
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    def __init__(
        self,
        nn_radius: float = 0.1,
        gs_threshold: float = 0.5,
        check_inputs: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if not (0.0 < nn_radius < float("inf")):
            raise ValueError(f"nn_radius must be a finite number > 0, got {nn_radius!r}")
        if not (0.0 <= gs_threshold <= 1.0):
            raise ValueError(f"gs_threshold must be in [0, 1], got {gs_threshold!r}")
        self.nn_radius = float(nn_radius)
        self.gs_threshold = float(gs_threshold)
        self.check_inputs = check_inputs
        for name in ("chamfer", "chamfer_cm", *_GRASP_STATES):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(self, output: ShapeGraspOutput, batch: Mapping[str, Tensor]) -> None:
        if self.check_inputs:
            validate_shape_grasp_inputs(
                output,
                batch,
                output_keys=("points", "grasp_logit", "width_logits", "approach", "baseline"),
                batch_keys=_GRASP_BATCH_KEYS,
            )
        pred = output.points.detach()
        terms = chamfer_terms(pred, batch["gt_points"].to(pred.dtype))
        chamfer, chamfer_cm = chamfer_metrics(pred, batch["gt_points"], batch["scale"], terms)
        stats = dense_grasp_stats(output, batch, self.nn_radius, terms)
        _append(self, chamfer=chamfer.float(), chamfer_cm=chamfer_cm.float())
        _append(self, **{name: stats[name] for name in _GRASP_STATES})

    def compute(self) -> dict[str, Tensor]:
        if _is_empty(self, "category"):
            return {key: torch.tensor(float("nan")) for key in (*CHAMFER_KEYS, *GRASP_KEYS)}
        states = {name: _cat(self, name) for name in _GRASP_STATES}
        out = summarize_chamfer(_cat(self, "chamfer"), _cat(self, "chamfer_cm"), states["category"])
        out.update(summarize_dense_grasps(states, self.gs_threshold))
        return out
