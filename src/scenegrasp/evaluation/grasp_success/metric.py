"""Success against coverage pooled over the frames of a split, overall and per category."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from scenegrasp.evaluation.grasp_success.check import GraspCheck, check_grasps
from scenegrasp.evaluation.grasp_success.coverage import (
    COVERAGE_LEVELS,
    SuccessCoverageCurve,
    coverage,
    curve_area,
    success_at_coverage,
    success_coverage_curve,
)
from scenegrasp.evaluation.grasp_success.scene_geometry import (
    MeshFor,
    ObjectGeometryCache,
    SceneGeometry,
    TableMode,
)
from scenegrasp.nocs.frame import NocsFrame
from scenegrasp.scenes.grasps import SceneGrasps


class ScoredGrasps(Protocol):
    """What :meth:`GraspSuccessCoverage.update` reads from predictions (camera frame)."""

    @property
    def poses(self) -> np.ndarray: ...  # (P, 4, 4)

    @property
    def widths(self) -> np.ndarray: ...  # (P,)

    @property
    def scores(self) -> np.ndarray: ...  # (P,)


@dataclass
class GraspSet:
    """A plain set of scored grasps: (P, 4, 4) poses, (P,) widths, (P,) scores."""

    poses: np.ndarray
    widths: np.ndarray
    scores: np.ndarray


@dataclass
class GraspEvalResult:
    """The grasp table of one split (and, in ``per_category``, of each category)."""

    curve: SuccessCoverageCurve
    area: float
    max_coverage: float
    mean_success: float
    success_at: dict[float, float]
    n_predictions: int
    n_ground_truth: int
    n_frames: int
    per_category: dict[str, GraspEvalResult] = field(default_factory=dict)

    def metrics(self, prefix: str = "grasp") -> dict[str, float]:
        """Flat ``{prefix/name: value}`` (and ``prefix/<category>/name``) for logs and tables."""
        out = {f"{prefix}/success_at_{round(100 * k)}": v for k, v in self.success_at.items()}
        out.update({f"{prefix}/auc": self.area, f"{prefix}/max_coverage": self.max_coverage,
                    f"{prefix}/mean_success": self.mean_success,
                    f"{prefix}/n_predictions": float(self.n_predictions),
                    f"{prefix}/n_ground_truth": float(self.n_ground_truth)})  # fmt: skip
        for cat, res in self.per_category.items():
            out.update(res.metrics(f"{prefix}/{cat}"))
        return out


def evaluate_pooled(
    pred_scores: np.ndarray,
    pred_success: np.ndarray,
    gt_cover_scores: np.ndarray,
    levels: Sequence[float] = COVERAGE_LEVELS,
    n_frames: int = 1,
) -> GraspEvalResult:
    """Curve and summaries of pooled predictions and GT cover scores (no per-category split)."""
    curve = success_coverage_curve(pred_scores, pred_success, gt_cover_scores)
    area, top = curve_area(curve), curve.max_coverage
    return GraspEvalResult(
        curve=curve,
        area=area,
        max_coverage=top,
        mean_success=area / top if top > 0 else float("nan"),
        success_at=success_at_coverage(curve, levels),
        n_predictions=len(np.asarray(pred_scores).reshape(-1)),
        n_ground_truth=curve.n_ground_truth,
        n_frames=n_frames,
    )


class GraspSuccessCoverage:
    """Accumulates frames (``update``) and computes the pooled grasp table (``compute``).

    Args:
        mesh_for: instance -> canonical mesh, used when ``update`` gets no geometry.
        radius: coverage radius (m); open_margin, friction: of :func:`check_grasps`.
        levels: coverage levels of the table.
        table: how a frame's table is found when the geometry is built here.
        sdf_resolution: distance grid cells (longest side) of the models (cached across frames).
        check_kwargs: further arguments of :func:`check_grasps`.
    """

    def __init__(
        self,
        mesh_for: MeshFor | None = None,
        *,
        radius: float = 0.02,
        open_margin: float = 0.02,
        friction: float = 0.5,
        levels: Sequence[float] = COVERAGE_LEVELS,
        table: TableMode = "auto",
        sdf_resolution: int = 64,
        check_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.mesh_for = mesh_for
        self.radius, self.open_margin, self.friction = radius, open_margin, friction
        self.levels = tuple(levels)
        self.table: TableMode = table
        self.cache = ObjectGeometryCache(sdf_resolution)
        self.check_kwargs = dict(check_kwargs or {})
        self.reset()

    def reset(self) -> None:
        self._pred_scores: list[np.ndarray] = []
        self._pred_success: list[np.ndarray] = []
        self._pred_category: list[np.ndarray] = []
        self._gt_cover: list[np.ndarray] = []
        self._gt_category: list[np.ndarray] = []
        self.n_frames = 0

    def geometry(self, frame: NocsFrame) -> SceneGeometry:
        if self.mesh_for is None:
            raise ValueError("pass a SceneGeometry to update() or mesh_for= to the evaluator")
        return SceneGeometry.from_frame(frame, self.mesh_for, table=self.table, cache=self.cache)

    def update(
        self,
        frame: NocsFrame,
        geometry: SceneGeometry | None,
        pred: ScoredGrasps,
        gt: SceneGrasps,
    ) -> GraspCheck:
        """Check one frame's predictions (camera frame) and record them with its GT grasps."""
        geometry = geometry if geometry is not None else self.geometry(frame)
        scores = np.asarray(pred.scores, dtype=np.float64).reshape(-1)
        check = check_grasps(geometry, np.asarray(pred.poses).reshape(-1, 4, 4), pred.widths,
                             open_margin=self.open_margin, friction=self.friction,
                             **self.check_kwargs)  # fmt: skip
        if len(scores) != len(check):
            raise ValueError(f"{len(check)} predicted poses but {len(scores)} scores")
        categories = {i.inst_id: i.category for i in frame.instances}
        self._pred_scores.append(scores)
        self._pred_success.append(check.success)
        self._pred_category.append(_categories(check.assigned_inst, categories))
        self._gt_cover.append(coverage(pred.poses, scores, gt.poses, self.radius))
        self._gt_category.append(_categories(gt.inst_ids, categories))
        self.n_frames += 1
        return check

    def compute(self) -> GraspEvalResult:
        """The pooled table over all frames so far, with one per category."""
        scores, success = _cat(self._pred_scores), _cat(self._pred_success).astype(bool)
        cover, pcat, gcat = _cat(self._gt_cover), _cat(self._pred_category), _cat(self._gt_category)
        result = evaluate_pooled(scores, success, cover, self.levels, self.n_frames)
        for name in sorted((set(gcat.tolist()) | set(pcat.tolist())) - {""}):
            p, g = pcat == name, gcat == name
            result.per_category[name] = evaluate_pooled(
                scores[p], success[p], cover[g], self.levels, self.n_frames
            )
        return result


def _categories(inst_ids: np.ndarray, categories: dict[int, str]) -> np.ndarray:
    return np.array([categories.get(int(i), "") for i in np.asarray(inst_ids)], dtype=object)


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)
