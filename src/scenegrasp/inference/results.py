"""What the predictor returns per object (numpy, original camera frame), and its prediction-file frame."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from scenegrasp.models.scene_net.decode import ObjectPrediction
from scenegrasp.predictions import (
    FramePrediction,
    Grasps,
    PredictedObject,
    validate_objects,
)

#: Smallest canonical box extent given to the evaluation format (it needs sizes > 0).
MIN_SIZE = 1e-6


def _no_values() -> np.ndarray:
    return np.zeros(0, dtype=np.float32)


def _no_peak() -> np.ndarray:
    return np.zeros(2)


@dataclass
class InferenceObject(PredictedObject):
    """One predicted object in the ORIGINAL camera frame (numpy, metres): the prediction record
    (:class:`~scenegrasp.predictions.PredictedObject`) plus what the predictor's pictures need.

    Attributes (beyond the record's):
        grasps: the grasps with success above the predictor's threshold, best first
            (``grasp_poses`` (G, 4, 4), ``grasp_widths`` (G,) m, ``grasp_scores`` (G,) read them).
        point_grasp_success: (N,) the decoded points' grasp success.
        peak_uv: (2,) the heatmap peak (u, v) in original-image pixels.
    """

    point_grasp_success: np.ndarray = field(default_factory=_no_values)
    peak_uv: np.ndarray = field(default_factory=_no_peak)

    @property
    def grasp_poses(self) -> np.ndarray:
        return self.grasps.poses

    @property
    def grasp_widths(self) -> np.ndarray:
        return self.grasps.widths

    @property
    def grasp_scores(self) -> np.ndarray:
        return self.grasps.scores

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
        grasps=Grasps(
            obj.grasp_poses.detach().float().cpu().numpy(),
            obj.grasp_width.detach().float().cpu().numpy(),
            obj.grasp_success.detach().float().cpu().numpy(),
        ),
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
