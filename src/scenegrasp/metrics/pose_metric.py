"""NOCS pose / detection mAP as a torchmetrics :class:`~torchmetrics.Metric` (DDP-safe).

:class:`PoseMAP` matches each frame's predictions to its ground truth in ``update`` (the
functional core, :func:`scenegrasp.metrics.pose_map.match_frames`) and keeps only the per-object
records as list states reduced with ``"cat"``: per prediction its class, score, frame index and
order in the frame, its match flags at every IoU threshold and pose threshold pair, whether it
takes part in the pose metrics; per GT object its class and whether it does. ``compute`` ranks
the predictions of each class over the whole dataset and computes AP
(:func:`~scenegrasp.metrics.pose_map.summarize_pose_map`), so the result does not depend on how
the frames were split into batches or processes. Definitions: :mod:`scenegrasp.metrics.pose_map`.

Equal scores are ranked by ``(frame index, object order)``; the frame index is the one passed to
``update`` (``frame_indices``, e.g. the dataset index under a ``DistributedSampler``), or a
running count of the frames this metric has seen. Only ties depend on it.

Every process must call ``update`` at least once (possibly with no frames) before ``compute``
under DDP, so that its states have their shapes.

:func:`evaluate_pose` scores a whole :class:`~scenegrasp.predictions.PredictionSet`
against GT frames (missing frames are counted, extra frames are an error); :func:`bench_pose_map`
times it on synthetic scenes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from scenegrasp.metrics.pose_map import (
    METRIC_KEYS,
    GTFrame,
    GTObject,
    PoseEvalConfig,
    gt_pose_arrays,
    match_frames,
    pred_pose_arrays,
    summarize_pose_map,
)
from scenegrasp.objects.categories import CATEGORIES
from scenegrasp.predictions import (
    FramePrediction,
    PredictedObject,
    PredictionFormatError,
    PredictionSet,
    align_frames,
    validate_objects,
)

__all__ = ["PoseMAP", "bench_pose_map", "evaluate_pose", "scalar_metrics", "synthetic_scenes"]

# list states and their dtypes: one row per prediction / per GT object (``iou_match`` and
# ``pose_match`` have one column per IoU threshold / pose threshold pair)
_PRED_STATES = {
    "pred_class": torch.int64,
    "pred_score": torch.float64,
    "pred_frame": torch.int64,
    "pred_order": torch.int64,
    "iou_match": torch.uint8,
    "pose_eligible": torch.uint8,
    "pose_match": torch.uint8,
}
_GT_STATES = {"gt_class": torch.int64, "gt_pose_eligible": torch.uint8}


class PoseMAP(Metric):
    """NOCS IoU25/50/75 and 5/10 deg x 2/5/10 cm mAP, per class and mean, with AP curves.

    ``update(predictions, gt_frames, frame_indices=None)``: ``predictions[i]`` (a
    :class:`~scenegrasp.predictions.FramePrediction` or anything with ``objects``
    carrying ``class_id, score, rotation, translation, scale, size``; ``None`` for a frame the
    method has no predictions for, counted in ``num_missing_frames``) and ``gt_frames[i]`` (a
    :class:`~scenegrasp.nocs.frame.NocsFrame`, or a :class:`~scenegrasp.metrics.pose_map.GTFrame`
    of :class:`~scenegrasp.metrics.pose_map.GTObject`) are the same frame.

    ``compute()`` -> the dict of :func:`~scenegrasp.metrics.pose_map.summarize_pose_map` (floats
    in percent, curves as lists) plus ``num_frames`` and ``num_missing_frames``;
    :func:`scalar_metrics` keeps the numbers only (for ``log_dict``).

    Args:
        config: protocol options (:class:`~scenegrasp.metrics.pose_map.PoseEvalConfig`).
        check_inputs: validate the predictions' pose fields in ``update``.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False
    num_frames: Tensor
    num_missing_frames: Tensor

    def __init__(
        self, config: PoseEvalConfig | None = None, check_inputs: bool = True, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.config = config or PoseEvalConfig()
        self.check_inputs = check_inputs
        self._n_iou = len(self.config.iou_thresholds)
        self._n_pose = self.config.pose_pairs().shape[0]
        for name in (*_PRED_STATES, *_GT_STATES):
            self.add_state(name, default=[], dist_reduce_fx="cat")
        self.add_state(
            "num_frames", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum"
        )
        self.add_state(
            "num_missing_frames", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum"
        )
        self._frames_seen = 0

    def reset(self) -> None:
        super().reset()
        self._frames_seen = 0

    def update(
        self,
        predictions: Sequence[Any],
        gt_frames: Sequence[Any],
        frame_indices: Sequence[int] | None = None,
    ) -> None:
        if len(predictions) != len(gt_frames):
            raise ValueError(f"{len(predictions)} prediction frames but {len(gt_frames)} GT frames")
        n = len(gt_frames)
        if frame_indices is None:
            idx = np.arange(self._frames_seen, self._frames_seen + n, dtype=np.int64)
        else:
            idx = np.asarray(frame_indices, dtype=np.int64).reshape(-1)
            if idx.shape[0] != n:
                raise ValueError(f"{idx.shape[0]} frame indices for {n} frames")
        self._frames_seen += n
        for pred, gt in zip(predictions, gt_frames):
            _check_pair(pred, gt, self.check_inputs)
        preds = [pred_pose_arrays(p) for p in predictions]
        gts = [gt_pose_arrays(g) for g in gt_frames]
        matches = match_frames(preds, gts, self.config)
        rows: dict[str, list[np.ndarray]] = {name: [] for name in (*_PRED_STATES, *_GT_STATES)}
        for m, f in zip(matches, idx):
            rows["pred_class"].append(m.pred_class)
            rows["pred_score"].append(m.pred_score)
            rows["pred_frame"].append(np.full(m.pred_class.shape, f, dtype=np.int64))
            rows["pred_order"].append(m.pred_order)
            rows["iou_match"].append(m.iou_match)
            rows["pose_eligible"].append(m.pose_eligible)
            rows["pose_match"].append(m.pose_match)
            rows["gt_class"].append(m.gt_class)
            rows["gt_pose_eligible"].append(m.gt_pose_eligible)
        tails = {"iou_match": (self._n_iou,), "pose_match": (self._n_pose,)}
        for name, dtype in {**_PRED_STATES, **_GT_STATES}.items():
            parts = rows[name]
            tail = tails.get(name, ())
            arr = np.concatenate(parts) if parts else np.zeros((0, *tail))
            # always append (even empty) so every rank's states have their shapes under DDP
            getattr(self, name).append(torch.from_numpy(np.ascontiguousarray(arr)).to(dtype))
        self.num_frames += n
        self.num_missing_frames += sum(p is None for p in predictions)

    def compute(self) -> dict[str, Any]:
        states = {name: _cat_np(getattr(self, name)) for name in (*_PRED_STATES, *_GT_STATES)}
        if states["iou_match"].ndim == 1:  # nothing was updated
            states["iou_match"] = states["iou_match"].reshape(0, self._n_iou)
            states["pose_match"] = states["pose_match"].reshape(0, self._n_pose)
        out = summarize_pose_map(**states, config=self.config)
        out["num_frames"] = int(self.num_frames)
        out["num_missing_frames"] = int(self.num_missing_frames)
        return out


def _cat_np(state: Any) -> np.ndarray:
    """A list state (before sync) or its concatenated tensor (after) as a numpy array."""
    if isinstance(state, list):
        if not state:
            return np.zeros(0)
        state = dim_zero_cat(state)
    assert isinstance(state, Tensor)
    return state.cpu().numpy()


def _check_pair(pred: Any, gt: Any, check_inputs: bool) -> None:
    gt_id = str(getattr(gt, "frame_id", "") or "")
    if pred is None:
        return
    pred_id = str(getattr(pred, "frame_id", "") or "")
    if pred_id and gt_id and pred_id != gt_id:
        raise PredictionFormatError(
            f"predictions of frame {pred_id!r} given for GT frame {gt_id!r}"
        )
    if check_inputs:
        validate_objects(pred_id or gt_id, list(pred.objects))


def scalar_metrics(result: dict[str, Any]) -> dict[str, float]:
    """The float entries of a :class:`PoseMAP` result (drops curves, lists and counts dicts)."""
    return {
        k: float(v)
        for k, v in result.items()
        if isinstance(v, (float, int)) and not isinstance(v, bool)
    }


def evaluate_pose(
    predictions: PredictionSet,
    gt_frames: Sequence[Any],
    config: PoseEvalConfig | None = None,
    batch_frames: int = 256,
) -> dict[str, Any]:
    """Score a prediction set against GT frames (in GT order) with :class:`PoseMAP`.

    Frames of the GT without predictions count as misses (``num_missing_frames``; the list in
    ``missing_frames``); predicted frames not in the GT raise
    :class:`~scenegrasp.predictions.PredictionFormatError`.
    """
    ids = [str(g.frame_id) for g in gt_frames]
    aligned = align_frames(predictions, ids)
    metric = PoseMAP(config)
    for s in range(0, len(ids), batch_frames):
        metric.update(
            aligned[s : s + batch_frames],
            gt_frames[s : s + batch_frames],
            range(s, min(s + batch_frames, len(ids))),
        )
    if not ids:
        metric.update([], [])
    out = metric.compute()
    out["missing_frames"] = [f for f, p in zip(ids, aligned) if p is None]
    out["method"] = predictions.method
    return out


# --------------------------------------------------------------------------------------------
# Benchmark


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) uniformly random rotations (QR of Gaussian matrices, det fixed to +1)."""
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    return q


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations about unit ``axis`` (n, 3) by ``angle`` (n,) radians (Rodrigues)."""
    K = np.zeros((axis.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K = K - K.transpose(0, 2, 1)
    a = angle[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def synthetic_scenes(
    n_frames: int, n_objects: int, seed: int = 0
) -> tuple[list[GTFrame], PredictionSet]:
    """Table-top-like GT frames (objects on a grid 0.4 m apart, 0.6-1.2 m from the camera,
    random classes, sizes, scales and poses) and noisy predictions of them (rotation noise
    ~4 deg, translation ~1.5 cm, scale ~5 %, random scores; every 5th object also a false
    positive). For benchmarks."""
    rng = np.random.default_rng(seed)
    cats = list(CATEGORIES.values())
    gts, preds = [], []
    for f in range(n_frames):
        fid = f"synthetic/{f:06d}"
        R = _random_rotations(rng, n_objects)
        gx = (np.arange(n_objects) % 3 - 1) * 0.4
        gy = (np.arange(n_objects) // 3 - 0.5) * 0.4
        t = np.stack([gx, gy, rng.uniform(0.6, 1.2, n_objects)], axis=1)
        objs, pobjs = [], []
        for k in range(n_objects):
            cat = cats[int(rng.integers(len(cats)))]
            size = rng.uniform(0.3, 1.0, 3)
            size /= np.linalg.norm(size)
            scale = float(rng.uniform(*cat.scale_range))
            hv = bool(rng.random() < 0.7) if cat.name == "mug" else None
            objs.append(GTObject(cat.nocs_id, R[k], t[k], scale, size, hv))
            axis = rng.normal(size=(1, 3))
            axis /= np.linalg.norm(axis)
            dR = _axis_angle(axis, np.deg2rad(rng.normal(0, 4.0, 1)))[0]
            score = float(rng.uniform(0.3, 1.0))
            t_pred = t[k] + rng.normal(0, 0.015, 3)
            s_pred = scale * float(np.exp(rng.normal(0, 0.05)))
            pobjs.append(PredictedObject(cat.nocs_id, score, dR @ R[k], t_pred, s_pred, size))
            if k % 5 == 4:  # a low-scoring duplicate: a false positive
                score = float(rng.uniform(0.0, 0.5))
                t_pred = t[k] + np.array([0.05, 0.0, 0.0])
                pobjs.append(PredictedObject(cat.nocs_id, score, R[k], t_pred, scale * 0.7, size))
        gts.append(GTFrame(fid, objs))
        preds.append(FramePrediction(fid, pobjs))
    return gts, PredictionSet.from_frames(preds, method="synthetic-noise")


def bench_pose_map(n_frames: int = 1000, n_objects: int = 5, seed: int = 0) -> dict[str, Any]:
    """Time :func:`evaluate_pose` (all metrics and curves) on :func:`synthetic_scenes`.

    Returns ``seconds`` (the evaluation only, not the scene synthesis), ``frames_per_second``,
    the sizes and the headline metrics (a sanity check of the run).
    """
    gts, preds = synthetic_scenes(n_frames, n_objects, seed)
    start = time.perf_counter()
    result = evaluate_pose(preds, gts)
    seconds = time.perf_counter() - start
    return {
        "seconds": seconds,
        "frames_per_second": n_frames / seconds if seconds > 0 else float("inf"),
        "n_frames": n_frames,
        "n_objects": n_objects,
        "n_predictions": int(sum(result["num_pred"].values())),
        **{k: result[k] for k in METRIC_KEYS},
    }
