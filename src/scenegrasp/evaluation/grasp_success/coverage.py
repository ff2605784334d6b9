"""Coverage of the ground-truth grasps and the success-coverage curve with its summaries."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

COVERAGE_LEVELS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)


def coverage(
    pred_poses: np.ndarray,
    pred_scores: np.ndarray,
    gt_poses: np.ndarray,
    radius: float = 0.02,
    chunk: int = 4096,
) -> np.ndarray:
    """Cover score of each ground-truth grasp: the best score of a prediction within reach.

    Args:
        pred_poses: (P, 4, 4) predicted grasp poses; pred_scores: (P,) their scores.
        gt_poses: (N, 4, 4) ground-truth grasp poses (same frame).
        radius: a prediction covers a GT grasp when their gripper bases (translations) are at
            most this far apart.
        chunk: GT grasps per KD-tree query (bounds the memory of the pair list).

    Returns:
        (N,) the highest score among the predictions within ``radius`` (``-inf`` if none): the GT
        grasp is covered at threshold ``tau`` iff this is ``>= tau``.
    """
    pred = np.asarray(pred_poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    scores = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
    gt = np.asarray(gt_poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    if len(pred) != len(scores):
        raise ValueError(f"{len(pred)} predicted poses but {len(scores)} scores")
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    out = np.full(len(gt), -np.inf)
    if not len(gt) or not len(pred):
        return out
    pred_tree = cKDTree(pred)
    for start in range(0, len(gt), chunk):
        part = cKDTree(gt[start : start + chunk])
        pairs = part.sparse_distance_matrix(pred_tree, radius, output_type="ndarray")
        np.maximum.at(out, pairs["i"] + start, scores[pairs["j"]])
    return out


@dataclass(frozen=True)
class SuccessCoverageCurve:
    """Success rate and coverage as the score threshold sweeps down; arrays of length K.

    Attributes:
        thresholds: the distinct predicted scores, descending; point k keeps scores >= it.
        success: kept successful / kept.  coverage: covered GT / all GT (NaN without GT).
        n_kept, n_success, n_covered: the counts behind them.
        n_ground_truth: number of GT grasps.
    """

    thresholds: np.ndarray
    success: np.ndarray
    coverage: np.ndarray
    n_kept: np.ndarray
    n_success: np.ndarray
    n_covered: np.ndarray
    n_ground_truth: int

    def __len__(self) -> int:
        return len(self.thresholds)

    @property
    def max_coverage(self) -> float:
        return float(self.coverage[-1]) if len(self) else float("nan")


def success_coverage_curve(
    pred_scores: np.ndarray, pred_success: np.ndarray, gt_cover_scores: np.ndarray
) -> SuccessCoverageCurve:
    """The curve of pooled predictions (P,) scores and success bools, and GT (N,) cover scores."""
    scores = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
    success = np.asarray(pred_success, dtype=bool).reshape(-1)
    cover = np.sort(np.asarray(gt_cover_scores, dtype=np.float64).reshape(-1))
    if len(scores) != len(success):
        raise ValueError(f"{len(scores)} scores but {len(success)} success flags")
    if np.isnan(scores).any():
        raise ValueError("predicted scores contain NaN")
    order = np.argsort(-scores, kind="stable")
    neg = -scores[order]  # ascending
    thresholds = -np.unique(neg)  # descending distinct scores
    n_kept = np.searchsorted(neg, -thresholds, side="right")
    cum = np.concatenate([[0], np.cumsum(success[order])])
    n_success = cum[n_kept]
    n_covered = len(cover) - np.searchsorted(cover, thresholds, side="left")
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = n_covered / len(cover) if len(cover) else np.full(len(thresholds), np.nan)
    return SuccessCoverageCurve(
        thresholds=thresholds,
        success=n_success / np.maximum(n_kept, 1),
        coverage=np.asarray(cov, dtype=np.float64),
        n_kept=n_kept,
        n_success=n_success,
        n_covered=n_covered,
        n_ground_truth=len(cover),
    )


def success_at_coverage(
    curve: SuccessCoverageCurve, levels: Sequence[float] = COVERAGE_LEVELS
) -> dict[float, float]:
    """Success rate at each coverage level, interpolated on the curve (NaN where not reached).

    Between the last point with coverage below the level and the first at or above it, linearly
    in coverage; the first point itself when its coverage is already at or above the level.
    """
    out: dict[float, float] = {}
    cov, suc = curve.coverage, curve.success
    for level in levels:
        reached = np.nonzero(cov >= level - 1e-12)[0] if len(curve) else np.zeros(0, int)
        if not len(reached):
            out[float(level)] = float("nan")
            continue
        k = int(reached[0])
        if k == 0 or cov[k] <= level:
            out[float(level)] = float(suc[k])
            continue
        w = (level - cov[k - 1]) / (cov[k] - cov[k - 1])
        out[float(level)] = float(suc[k - 1] + w * (suc[k] - suc[k - 1]))
    return out


def curve_area(curve: SuccessCoverageCurve) -> float:
    """Success integrated over coverage from 0 to the coverage reached (trapezoid, raw curve)."""
    if not len(curve) or np.isnan(curve.coverage).any():
        return float("nan")
    cov = np.concatenate([[0.0], curve.coverage])
    suc = np.concatenate([[curve.success[0]], curve.success])
    return float(np.sum(np.diff(cov) * (suc[1:] + suc[:-1]) / 2.0))
