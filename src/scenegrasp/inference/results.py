"""What the predictor returns per object (numpy, original camera frame), and its prediction-file frame."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from scenegrasp.models.scene_net.decode import ObjectPrediction
from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.predictions import (
    FramePrediction,
    Grasps,
    PredictedObject,
    validate_objects,
)

#: Smallest canonical box extent given to the evaluation format (it needs sizes > 0).
MIN_SIZE = 1e-6


@dataclass
class InferenceObject:
    """One predicted object in the ORIGINAL camera frame (numpy, metres).

    Attributes:
        class_id: NOCS id 1..6; ``score``: heatmap peak value in [0, 1].
        rotation: (3, 3) canonical -> camera, det +1; ``translation`` (3,);
            ``p_cam = t + R (scale p_canonical)``; ``scale``: bbox diagonal (m).
        size: (3,) canonical box extents of the decoded shape (unit-diagonal units; the metric
            box is ``scale * size``), as :class:`~scenegrasp.predictions.
            PredictedObject`.
        points: (N, 3) float32 decoded surface points, camera frame; ``points_canonical`` the
            same in the canonical frame; ``point_grasp_success`` (N,) their grasp success.
        grasp_poses: (G, 4, 4) float32 grasp poses (camera frame) with success above the
            threshold, sorted by ``grasp_scores`` (G,) descending; ``grasp_widths`` (G,) m.
        peak_uv: (2,) the heatmap peak (u, v) in original-image pixels.
    """

    class_id: int
    score: float
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    size: np.ndarray
    points: np.ndarray
    points_canonical: np.ndarray
    point_grasp_success: np.ndarray
    grasp_poses: np.ndarray
    grasp_widths: np.ndarray
    grasp_scores: np.ndarray
    peak_uv: np.ndarray

    @property
    def category(self) -> str:
        cat = ID_TO_CATEGORY.get(self.class_id)
        return cat.name if cat is not None else f"class_{self.class_id}"

    @property
    def metric_size(self) -> np.ndarray:
        """(3,) the 3D box's extents in metres."""
        return self.scale * self.size


def canonical_box_size(points: np.ndarray) -> np.ndarray:
    """(3,) canonical box extents of decoded (N, 3) canonical points, scaled to a unit diagonal.

    The canonical frame is unit-diagonal by definition (the metric box is ``scale x size``, and
    the scale head is trained on the box diagonal), so only the proportions of the decoded
    shape's extents are used: a decoder that scatters a few points outside the object would
    otherwise inflate the box the evaluation scores. No points: the unit-diagonal cube.
    """
    if len(points) == 0:
        return np.full(3, 1.0 / math.sqrt(3.0))
    extent = np.maximum(points.max(axis=0) - points.min(axis=0), MIN_SIZE)
    return np.maximum(extent / np.linalg.norm(extent), MIN_SIZE)


def _to_numpy(obj: ObjectPrediction, to_original: np.ndarray) -> InferenceObject:
    canonical = obj.points_canonical.detach().float().cpu().numpy()
    size = canonical_box_size(canonical)
    v, u = (float(x) for x in obj.peak.cpu())
    peak = to_original @ np.array([u, v, 1.0])
    return InferenceObject(
        class_id=int(obj.class_id),
        score=float(obj.score),
        rotation=obj.rotation.detach().double().cpu().numpy(),
        translation=obj.translation.detach().double().cpu().numpy(),
        scale=float(obj.scale),
        size=size.astype(np.float64),
        points=obj.points.detach().float().cpu().numpy(),
        points_canonical=canonical,
        point_grasp_success=obj.point_grasp_success.detach().float().cpu().numpy(),
        grasp_poses=obj.grasp_poses.detach().float().cpu().numpy(),
        grasp_widths=obj.grasp_width.detach().float().cpu().numpy(),
        grasp_scores=obj.grasp_success.detach().float().cpu().numpy(),
        peak_uv=peak,
    )


def to_frame_prediction(frame_id: str, objects: Sequence[InferenceObject]) -> FramePrediction:
    """The objects as one :class:`FramePrediction` (``scenegrasp eval``'s format), validated."""
    converted = [
        PredictedObject(
            class_id=o.class_id,
            score=float(np.clip(o.score, 0.0, 1.0)),
            rotation=o.rotation,
            translation=o.translation,
            scale=o.scale,
            size=np.maximum(o.size, MIN_SIZE),
            points=o.points,
            points_canonical=o.points_canonical,
            grasps=Grasps(
                o.grasp_poses, np.maximum(o.grasp_widths, 0.0), np.clip(o.grasp_scores, 0.0, 1.0)
            ),
        )
        for o in objects
    ]
    validate_objects(frame_id, converted, source="predictor")
    return FramePrediction(str(frame_id), converted)
