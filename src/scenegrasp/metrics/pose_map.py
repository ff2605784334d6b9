"""NOCS pose / detection mAP: the functional core (numpy), as NOCS and its successors compute it.

The protocol: docs/evaluation.md#pose-and-detection-map.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scenegrasp.geometry.boxes import box_corners, iou_3d, iou_3d_batch
from scenegrasp.geometry.rotations import rotation_error_deg, translation_error_cm
from scenegrasp.objects.categories import CATEGORIES, ID_TO_CATEGORY, instance_symmetric

__all__ = [
    "CM_THRESHOLDS",
    "DEGREE_THRESHOLDS",
    "EVAL_CLASS_IDS",
    "IOU_THRESHOLDS",
    "METRIC_KEYS",
    "FrameMatches",
    "GTFrame",
    "GTObject",
    "PoseArrays",
    "PoseEvalConfig",
    "average_precision",
    "box_corners",
    "gt_pose_arrays",
    "iou_3d",
    "iou_3d_batch",
    "match_frames",
    "pred_pose_arrays",
    "rotation_error_deg",
    "summarize_pose_map",
    "translation_error_cm",
]

IOU_THRESHOLDS: tuple[float, ...] = tuple(i / 100 for i in range(101))
DEGREE_THRESHOLDS: tuple[float, ...] = (*(float(d) for d in range(61)), 360.0)
CM_THRESHOLDS: tuple[float, ...] = (*(float(c) for c in range(101)), math.inf)
REPORTED_IOU: dict[str, float] = {"iou25": 0.25, "iou50": 0.5, "iou75": 0.75}
REPORTED_POSE: dict[str, tuple[float, float]] = {
    f"{d}deg{c}cm": (float(d), float(c)) for d in (5, 10) for c in (2, 5, 10)
}
METRIC_KEYS: tuple[str, ...] = (*REPORTED_IOU, *REPORTED_POSE)
#: the evaluated classes, 1..6 (0, the distractor, is not)
EVAL_CLASS_IDS: tuple[int, ...] = tuple(c.nocs_id for c in CATEGORIES.values())


@dataclass(frozen=True)
class PoseEvalConfig:
    """Options of the evaluation (defaults: the NOCS protocol with the exact IoU).

    Attributes:
        legacy_iou: use the NOCS axis-0 IoU and its 20-rotation symmetric search.
        symmetric_step_deg: grid step of the symmetric IoU search over [0, 180) (exact mode).
        refine_levels: halvings of the local refinement around the best grid sample.
        use_matches_for_pose: NOCS's ``use_matches_for_pose`` (see the module docstring).
        pose_iou_gate: the IoU threshold whose matches gate the pose metrics (0.1).
        iou_thresholds, degree_thresholds, cm_thresholds: the grids (module docstring).
    """

    legacy_iou: bool = False
    symmetric_step_deg: float = 5.0
    refine_levels: int = 6
    use_matches_for_pose: bool = True
    pose_iou_gate: float = 0.1
    iou_thresholds: tuple[float, ...] = IOU_THRESHOLDS
    degree_thresholds: tuple[float, ...] = DEGREE_THRESHOLDS
    cm_thresholds: tuple[float, ...] = CM_THRESHOLDS

    def __post_init__(self) -> None:
        if not 0 < self.symmetric_step_deg <= 180:
            raise ValueError(
                f"symmetric_step_deg must be in (0, 180], got {self.symmetric_step_deg}"
            )
        if self.refine_levels < 0:
            raise ValueError(f"refine_levels must be >= 0, got {self.refine_levels}")
        if self.pose_iou_gate not in self.iou_thresholds:
            raise ValueError(f"pose_iou_gate {self.pose_iou_gate} is not one of the IoU thresholds")
        for key, thr in REPORTED_IOU.items():
            if thr not in self.iou_thresholds:
                raise ValueError(f"the IoU grid lacks {thr} ({key})")
        for key, (d, c) in REPORTED_POSE.items():
            if d not in self.degree_thresholds or c not in self.cm_thresholds:
                raise ValueError(f"the degree/cm grids lack {d} deg / {c} cm ({key})")

    @property
    def degree_curve(self) -> tuple[float, ...]:
        """Degree thresholds of the AP-vs-degree curve (the grid without the 360 sentinel)."""
        return tuple(d for d in self.degree_thresholds if d < 360)

    @property
    def cm_curve(self) -> tuple[float, ...]:
        """cm thresholds of the AP-vs-cm curve (the grid without the ``inf`` sentinel)."""
        return tuple(c for c in self.cm_thresholds if math.isfinite(c))

    def pose_pairs(self) -> np.ndarray:
        """(K, 2) (degree, cm) threshold pairs that are matched: the reported six, then
        ``(d, max cm)`` for the degree curve, then ``(max degree, c)`` for the cm curve."""
        d_max, c_max = max(self.degree_thresholds), max(self.cm_thresholds)
        pairs = [*REPORTED_POSE.values()]
        pairs += [(d, c_max) for d in self.degree_curve]
        pairs += [(d_max, c) for c in self.cm_curve]
        return np.asarray(pairs, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Inputs


@dataclass(frozen=True)
class GTObject:
    """A light ground-truth record (what the evaluation reads of a :class:`NocsInstance`)."""

    class_id: int
    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,) m
    scale: float  # bbox diagonal, m
    size: np.ndarray  # (3,) canonical extents
    handle_visible: bool | None = None


@dataclass
class GTFrame:
    """A light ground-truth frame: ``frame_id`` and its objects (like :class:`NocsFrame`)."""

    frame_id: str
    objects: list[GTObject] = field(default_factory=list)


@dataclass
class PoseArrays:
    """One frame's objects as arrays (N objects, distractors removed).

    Attributes:
        class_id: (N,) int64 in 1..6. score: (N,) float64 (1 for GT).
        rotation: (N, 3, 3). translation: (N, 3) m. extents: (N, 3) metric box extents
        (``scale * size``). symmetric: (N,) bool, the GT symmetry rule (False for predictions).
    """

    class_id: np.ndarray
    score: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    extents: np.ndarray
    symmetric: np.ndarray

    def __len__(self) -> int:
        return int(self.class_id.shape[0])


def _stack_objects(
    objs: Sequence[Any], scores: Sequence[float], symmetric: Sequence[bool]
) -> PoseArrays:
    n = len(objs)
    if n == 0:
        return PoseArrays(
            np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3, 3)), np.zeros((0, 3)),
            np.zeros((0, 3)), np.zeros(0, bool),
        )  # fmt: skip
    return PoseArrays(
        class_id=np.array([int(o.class_id) for o in objs], dtype=np.int64),
        score=np.asarray(scores, dtype=np.float64),
        rotation=np.stack([np.asarray(o.rotation, np.float64) for o in objs]).reshape(n, 3, 3),
        translation=np.stack([np.asarray(o.translation, np.float64) for o in objs]).reshape(n, 3),
        extents=np.stack(
            [float(o.scale) * np.asarray(o.size, np.float64).reshape(3) for o in objs]
        ),
        symmetric=np.asarray(symmetric, dtype=bool),
    )


#: The GT symmetry rule (kept under its evaluation name).
gt_symmetric = instance_symmetric


def gt_pose_arrays(frame: Any) -> PoseArrays:
    """A GT frame (a :class:`NocsFrame`, its ``instances``, or a :class:`GTFrame`) as arrays.

    Distractors (class 0) are dropped. Raises ValueError for an object of an evaluated class
    without a pose or size (e.g. NOCS CAMERA before :mod:`scenegrasp.nocs.pose_recovery`).
    """
    objs = getattr(frame, "instances", None)
    if objs is None:
        objs = frame.objects
    frame_id = getattr(frame, "frame_id", "")
    kept = []
    for k, o in enumerate(objs):
        cid = int(o.class_id)
        if cid == 0:
            continue
        if cid not in ID_TO_CATEGORY:
            raise ValueError(f"GT frame {frame_id!r}, object {k}: unknown class id {cid}")
        if getattr(o, "rotation", None) is None or getattr(o, "size", None) is None:
            raise ValueError(
                f"GT frame {frame_id!r}, object {k} ({ID_TO_CATEGORY[cid].name}): no pose or size "
                "(recover NOCS CAMERA poses with scenegrasp.nocs.pose_recovery first)"
            )
        kept.append(o)
    sym = [gt_symmetric(int(o.class_id), getattr(o, "handle_visible", None)) for o in kept]
    return _stack_objects(kept, [1.0] * len(kept), sym)


def pred_pose_arrays(frame: Any) -> PoseArrays:
    """A frame prediction (anything with ``objects`` of ``class_id, score, rotation,
    translation, scale, size``) as arrays; ``None`` (a missing frame) gives no objects."""
    objs = [] if frame is None else list(frame.objects)
    return _stack_objects(objs, [float(o.score) for o in objs], [False] * len(objs))


# --------------------------------------------------------------------------------------------
# Matching


@dataclass
class FrameMatches:
    """What one frame contributes (P predictions and G GT objects of evaluated classes).

    Attributes:
        pred_class, pred_score, pred_order: (P,) class, score and the object's index in the
            frame (the tie-break of equal scores).
        iou_match: (P, T) bool, matched at each IoU threshold.
        pose_eligible: (P,) bool, takes part in the pose metrics (IoU-gate match).
        pose_match: (P, K) bool, matched at each pose threshold pair (:meth:`pose_pairs`).
        gt_class: (G,) class. gt_pose_eligible: (G,) bool.
    """

    pred_class: np.ndarray
    pred_score: np.ndarray
    pred_order: np.ndarray
    iou_match: np.ndarray
    pose_eligible: np.ndarray
    pose_match: np.ndarray
    gt_class: np.ndarray
    gt_pose_eligible: np.ndarray


def _greedy(allowed: np.ndarray, orders: np.ndarray, n_gt: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one matching for many thresholds at once.

    Args:
        allowed: (T, P, G) bool, prediction i may take GT j at threshold s.
        orders: (P, G) the order in which prediction i tries the GT.
    Returns:
        pred_match (T, P) int (-1 = none), gt_taken (T, G) bool.
    """
    n_thr, n_pred = allowed.shape[:2]
    pred_match = np.full((n_thr, n_pred), -1, dtype=np.int64)
    taken = np.zeros((n_thr, n_gt), dtype=bool)
    if n_gt == 0:  # a predicted class absent from this frame's GT: every prediction unmatched
        return pred_match, taken
    rows = np.arange(n_thr)
    for i in range(n_pred):
        order = orders[i]
        cand = allowed[:, i, order] & ~taken[:, order]
        has = cand.any(axis=1)
        j = order[cand.argmax(axis=1)]
        pred_match[has, i] = j[has]
        taken[rows[has], j[has]] = True
    return pred_match, taken


def _match_class(
    pred: PoseArrays, gt: PoseArrays, ious: np.ndarray, cfg: PoseEvalConfig, pairs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Matching of one class in one frame; ``pred`` in rank order, ``ious`` (P, G).

    Returns iou_match (P, T), pose_eligible (P,), pose_match (P, K), gt_pose_eligible (G,).
    """
    n_pred, n_gt = len(pred), len(gt)
    thr = np.asarray(cfg.iou_thresholds)
    # NOCS: np.argsort(iou)[::-1] -> equal IoUs tried last index first
    orders = np.argsort(ious, axis=1, kind="stable")[:, ::-1]
    pm, gt_taken = _greedy(ious[None] > thr[:, None, None], orders, n_gt)
    iou_match = (pm >= 0).T
    gate = cfg.iou_thresholds.index(cfg.pose_iou_gate)
    if cfg.use_matches_for_pose:
        p_ok, g_ok = pm[gate] >= 0, gt_taken[gate]
    else:
        p_ok, g_ok = np.ones(n_pred, bool), np.ones(n_gt, bool)
    pose_match = np.zeros((n_pred, pairs.shape[0]), dtype=bool)
    pi, gi = np.flatnonzero(p_ok), np.flatnonzero(g_ok)
    if pi.size and gi.size:
        deg = rotation_error_deg(
            pred.rotation[pi, None], gt.rotation[None, gi], gt.symmetric[None, gi]
        )
        cm = translation_error_cm(pred.translation[pi, None], gt.translation[None, gi])
        allowed = (deg[None] <= pairs[:, 0, None, None]) & (cm[None] <= pairs[:, 1, None, None])
        pose_orders = np.argsort(deg + cm, axis=1, kind="stable")
        ppm, _ = _greedy(allowed, pose_orders, gi.size)
        pose_match[pi] = (ppm >= 0).T
    return iou_match, p_ok, pose_match, g_ok


def _rank(pred: PoseArrays) -> np.ndarray:
    """Indices of the predictions by descending score, ties in frame order."""
    return np.argsort(-pred.score, kind="stable")


def _frame_pairs(pred: PoseArrays, gt: PoseArrays) -> tuple[np.ndarray, np.ndarray]:
    """All same-class (prediction, GT) index pairs of a frame."""
    pi, gi = np.nonzero(pred.class_id[:, None] == gt.class_id[None, :])
    return pi, gi


def match_frames(
    preds: Sequence[PoseArrays], gts: Sequence[PoseArrays], config: PoseEvalConfig | None = None
) -> list[FrameMatches]:
    """Match the predictions of each frame to its GT (module docstring); the IoUs of all
    frames' same-class pairs are computed in one batch. ``preds[i]`` and ``gts[i]`` are the same
    frame (an empty :class:`PoseArrays` for a frame without predictions)."""
    cfg = config or PoseEvalConfig()
    if len(preds) != len(gts):
        raise ValueError(f"{len(preds)} prediction frames but {len(gts)} GT frames")
    pairs = cfg.pose_pairs()
    frame_pairs = [_frame_pairs(p, g) for p, g in zip(preds, gts)]
    pred_cols = [
        _gather(preds, [fp[0] for fp in frame_pairs], name)
        for name in ("extents", "rotation", "translation")
    ]
    gt_cols = [
        _gather(gts, [fp[1] for fp in frame_pairs], name)
        for name in ("extents", "rotation", "translation", "symmetric")
    ]
    all_ious = iou_3d_batch(
        *pred_cols, *gt_cols, legacy=cfg.legacy_iou, symmetric_step_deg=cfg.symmetric_step_deg,
        refine_levels=cfg.refine_levels,
    )  # fmt: skip
    out, start = [], 0
    for pred, gt, (pi, gi) in zip(preds, gts, frame_pairs):
        ious = np.zeros((len(pred), len(gt)))
        ious[pi, gi] = all_ious[start : start + pi.size]
        start += pi.size
        out.append(_match_frame(pred, gt, ious, cfg, pairs))
    return out


def _gather(frames: Sequence[PoseArrays], rows: Sequence[np.ndarray], name: str) -> np.ndarray:
    """``getattr(frame, name)[rows]`` of every frame, concatenated."""
    parts = [getattr(f, name)[r] for f, r in zip(frames, rows)]
    if parts:
        return np.concatenate(parts)
    return getattr(_stack_objects([], [], []), name)


def _subset(a: PoseArrays, idx: np.ndarray) -> PoseArrays:
    return PoseArrays(*(getattr(a, f)[idx] for f in PoseArrays.__dataclass_fields__))


def _match_frame(
    pred: PoseArrays, gt: PoseArrays, ious: np.ndarray, cfg: PoseEvalConfig, pairs: np.ndarray
) -> FrameMatches:
    n_pred, n_thr = len(pred), len(cfg.iou_thresholds)
    iou_match = np.zeros((n_pred, n_thr), dtype=bool)
    pose_eligible = np.zeros(n_pred, dtype=bool)
    pose_match = np.zeros((n_pred, pairs.shape[0]), dtype=bool)
    gt_eligible = np.zeros(len(gt), dtype=bool)
    rank = _rank(pred)
    for cid in np.unique(np.concatenate([pred.class_id, gt.class_id])):
        pi = rank[pred.class_id[rank] == cid]
        gi = np.flatnonzero(gt.class_id == cid)
        im, pe, pm, ge = _match_class(
            _subset(pred, pi), _subset(gt, gi), ious[np.ix_(pi, gi)], cfg, pairs
        )
        iou_match[pi], pose_eligible[pi], pose_match[pi], gt_eligible[gi] = im, pe, pm, ge
    return FrameMatches(
        pred_class=pred.class_id.copy(),
        pred_score=pred.score.copy(),
        pred_order=np.arange(n_pred, dtype=np.int64),
        iou_match=iou_match,
        pose_eligible=pose_eligible,
        pose_match=pose_match,
        gt_class=gt.class_id.copy(),
        gt_pose_eligible=gt_eligible,
    )


# --------------------------------------------------------------------------------------------
# AP and the summary


def average_precision(matched: np.ndarray, n_gt: int) -> np.ndarray:
    """NOCS's VOC all-point AP (module docstring) of ranked predictions, per threshold.

    Args:
        matched: (P, T) bool, predictions in rank order (best first), matched at threshold t.
        n_gt: the number of GT objects (> 0; the recall denominator).
    Returns:
        (T,) AP in [0, 1]; 0 where no prediction is matched.
    """
    matched = np.asarray(matched, dtype=bool)
    if matched.ndim == 1:
        matched = matched[:, None]
    n_pred, n_thr = matched.shape
    if n_gt <= 0:
        raise ValueError("average_precision needs at least one GT object")
    tp = np.cumsum(matched, axis=0, dtype=np.float64)
    zeros, ones = np.zeros((1, n_thr)), np.ones((1, n_thr))
    precision = np.concatenate([zeros, tp / np.arange(1, n_pred + 1)[:, None], zeros])
    recall = np.concatenate([zeros, tp / n_gt, ones])
    precision = np.maximum.accumulate(precision[::-1], axis=0)[::-1]
    return ((recall[1:] - recall[:-1]) * precision[1:]).sum(axis=0)


def _ranked(score: np.ndarray, frame: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Indices by descending score, ties by frame index then object order."""
    return np.lexsort((order, frame, -score))


def summarize_pose_map(
    pred_class: np.ndarray,
    pred_score: np.ndarray,
    pred_frame: np.ndarray,
    pred_order: np.ndarray,
    iou_match: np.ndarray,
    pose_eligible: np.ndarray,
    pose_match: np.ndarray,
    gt_class: np.ndarray,
    gt_pose_eligible: np.ndarray,
    config: PoseEvalConfig | None = None,
) -> dict[str, Any]:
    """The metrics from the concatenated :class:`FrameMatches` of every frame.

    Args: the :class:`FrameMatches` fields concatenated over frames (P predictions, G GT), plus
        ``pred_frame`` (P,) int, the frame's global index (the tie-break of equal scores).
    Returns:
        ``{key: mean over classes with GT (percent)}`` for :data:`METRIC_KEYS`, the same per
        class as ``f"{key}/{name}"``, ``num_gt`` / ``num_pred`` ``{name: int}``, ``classes``
        (names with GT) and ``curves``: ``iou`` / ``degree`` / ``cm``, each ``{"thresholds":
        [...], name: [AP percent ...], "mean": [...]}`` (degree curve at the largest cm
        threshold, cm curve at the largest degree threshold). NaN means when no class has GT.
    """
    cfg = config or PoseEvalConfig()
    n_rep = len(REPORTED_POSE)
    n_deg = len(cfg.degree_curve)
    thr_iou = list(cfg.iou_thresholds)
    iou_cols = [thr_iou.index(t) for t in REPORTED_IOU.values()]
    per_class: dict[str, dict[str, Any]] = {}
    num_gt, num_pred = {}, {}
    for cid in EVAL_CLASS_IDS:
        name = ID_TO_CATEGORY[cid].name
        n_gt = int((gt_class == cid).sum())
        sel = np.flatnonzero(pred_class == cid)
        num_gt[name], num_pred[name] = n_gt, int(sel.size)
        if n_gt == 0:
            continue
        sel = sel[_ranked(pred_score[sel], pred_frame[sel], pred_order[sel])]
        iou_ap = average_precision(iou_match[sel], n_gt)
        psel = sel[pose_eligible[sel].astype(bool)]
        n_pose_gt = int(((gt_class == cid) & gt_pose_eligible.astype(bool)).sum())
        if n_pose_gt:
            pose_ap = average_precision(pose_match[psel], n_pose_gt)
        else:
            pose_ap = np.zeros(pose_match.shape[1])
        per_class[name] = {"iou": 100 * iou_ap, "pose": 100 * pose_ap}

    out: dict[str, Any] = {}
    names = list(per_class)
    for key, col in zip(REPORTED_IOU, iou_cols):
        _put(out, key, {n: per_class[n]["iou"][col] for n in names})
    for k, key in enumerate(REPORTED_POSE):
        _put(out, key, {n: per_class[n]["pose"][k] for n in names})
    curves: dict[str, Any] = {}
    for curve, thresholds, cols, part in (
        ("iou", thr_iou, slice(None), "iou"),
        ("degree", list(cfg.degree_curve), slice(n_rep, n_rep + n_deg), "pose"),
        ("cm", list(cfg.cm_curve), slice(n_rep + n_deg, None), "pose"),
    ):
        entry: dict[str, Any] = {"thresholds": thresholds}
        for n in names:
            entry[n] = per_class[n][part][cols].tolist()
        stack = np.array([per_class[n][part][cols] for n in names])
        entry["mean"] = stack.mean(0).tolist() if names else [math.nan] * len(thresholds)
        curves[curve] = entry
    out.update(classes=names, num_gt=num_gt, num_pred=num_pred, curves=curves)
    return out


def _put(out: dict[str, Any], key: str, values: dict[str, float]) -> None:
    out[key] = float(np.mean(list(values.values()))) if values else math.nan
    for name, value in values.items():
        out[f"{key}/{name}"] = float(value)
