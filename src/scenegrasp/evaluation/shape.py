"""Shape accuracy per category: the Chamfer distance of predicted to ground-truth shapes.

Definitions (both computed in the ground-truth object's canonical frame, REFERENCE section 6):

* predicted points in that frame: the prediction's canonical points when it has them (the
  decoder's output before posing), else its camera-frame points brought back with its own
  pose, ``R^T (p - t) / s``; ground-truth points: ``n_gt_points`` samples of the ground-truth
  mesh's surface (seeded by model id);
* ``chamfer`` (canonical units, squared): the mean over predicted points of the squared distance
  to the nearest ground-truth point plus the mean the other way, the stage-1 training metric;
* ``chamfer_cm``: the same with Euclidean (not squared) distances, both clouds scaled by the
  ground-truth metric scale, in centimetres (the paper's Table II unit, 1e-2 m).

A ground-truth object is scored with the highest-scoring prediction of its class whose 3D IoU
with it is at least ``match_iou`` (0.25, the detection threshold of the paper's pose table),
each prediction used once; ground-truth objects without such a prediction are counted per
category as ``unmatched`` and not scored (their shape was not predicted at all).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ChamferAccumulator", "chamfer_distances"]


def chamfer_distances(pred: np.ndarray, gt: np.ndarray, scale: float) -> tuple[float, float]:
    """(squared Chamfer in canonical units, Euclidean Chamfer in cm at ``scale``).

    Args:
        pred: (N, 3) canonical points; gt: (M, 3) canonical points; scale: metric scale (m).
    """
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred.ndim != 2 or pred.shape[1] != 3 or gt.ndim != 2 or gt.shape[1] != 3:
        raise ValueError(f"point clouds must be (N, 3), got {pred.shape} and {gt.shape}")
    if not len(pred) or not len(gt):
        raise ValueError("Chamfer distance of an empty point cloud is undefined")
    d_pg, _ = cKDTree(gt).query(pred)
    d_gp, _ = cKDTree(pred).query(gt)
    squared = float(np.mean(d_pg**2) + np.mean(d_gp**2))
    euclid_cm = 100.0 * scale * float(np.mean(d_pg) + np.mean(d_gp))
    return squared, euclid_cm


@dataclass
class ChamferAccumulator:
    """Per-category Chamfer over frames: ``add`` matched pairs, ``compute`` the table."""

    categories: Sequence[str]
    values: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    unmatched: dict[str, int] = field(default_factory=dict)

    def add(self, category: str, pred_canonical: np.ndarray, gt_canonical: np.ndarray,
            scale: float) -> None:  # fmt: skip
        self.values.setdefault(category, []).append(
            chamfer_distances(pred_canonical, gt_canonical, scale)
        )

    def add_unmatched(self, category: str) -> None:
        self.unmatched[category] = self.unmatched.get(category, 0) + 1

    def compute(self) -> dict[str, float]:
        """``chamfer/<cat>``, ``chamfer_cm/<cat>``, ``shape_matched/<cat>``,
        ``shape_unmatched/<cat>`` and the means over categories with matches."""
        out: dict[str, float] = {}
        means_sq, means_cm = [], []
        for cat in self.categories:
            vals = self.values.get(cat, [])
            out[f"shape_matched/{cat}"] = float(len(vals))
            out[f"shape_unmatched/{cat}"] = float(self.unmatched.get(cat, 0))
            if vals:
                sq, cm = np.mean(np.asarray(vals), axis=0)
                out[f"chamfer/{cat}"], out[f"chamfer_cm/{cat}"] = float(sq), float(cm)
                means_sq.append(sq)
                means_cm.append(cm)
            else:
                out[f"chamfer/{cat}"] = out[f"chamfer_cm/{cat}"] = float("nan")
        out["chamfer/mean"] = float(np.mean(means_sq)) if means_sq else float("nan")
        out["chamfer_cm/mean"] = float(np.mean(means_cm)) if means_cm else float("nan")
        return out


def match_for_shape(
    pred_classes: np.ndarray,
    pred_scores: np.ndarray,
    gt_classes: np.ndarray,
    iou: Callable[[int, int], float],
    match_iou: float = 0.25,
) -> dict[int, int]:
    """Greedy one-to-one matching ``{gt index: pred index}`` by score, same class, IoU >= match_iou.

    Args:
        pred_classes, pred_scores: (P,); gt_classes: (G,);
        iou: ``iou(pred index, gt index)`` -> 3D IoU (symmetry-aware).
    """
    taken: set[int] = set()
    out: dict[int, int] = {}
    for p in np.argsort(-np.asarray(pred_scores), kind="stable"):
        best, best_iou = -1, match_iou
        for g in np.nonzero(np.asarray(gt_classes) == pred_classes[p])[0]:
            if int(g) in taken:
                continue
            value = iou(int(p), int(g))
            if value >= best_iou:
                best, best_iou = int(g), value
        if best >= 0:
            taken.add(best)
            out[best] = int(p)
    return out
