"""Stage 1 judged in the scene: everything true except what stage 1 decodes.

Each evaluated ground-truth object (:func:`~scenegrasp.evaluation.oracle.evaluated_instances`)
is decoded by the stage-1 model from its own embedding (the stage-1 encoding of its
ground-truth mesh, as ``scenegrasp embed objects`` writes it into ``<root>/embeddings.npz``) at
its ground-truth metric scale and class, and placed at its ground-truth pose: shape and grasps
are stage 1's, pose, scale, class and detection are exact. ``scenegrasp eval predictions=stage1``
scores these predictions with the same tables as a real prediction set, so the grasp table is the
upper bound of what the whole system can reach with this stage 1, and its distance from the
oracle's 100 % is stage 1's alone.

Decoded grasps follow the predictor's rule (:func:`~scenegrasp.models.scene_net.decode.
to_camera`): every decoded point is a grasp, posed by :func:`~scenegrasp.gripper.grasp_pose`
with its approach, baseline and width, scored by its grasp success; the box size is that of the
decoded canonical points (:func:`~scenegrasp.inference.predictor.canonical_box_size`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from scenegrasp.config import ConfigError
from scenegrasp.evaluation.oracle import evaluated_instances
from scenegrasp.gripper import grasp_pose
from scenegrasp.inference.grasp_filter import GraspFilterConfig, free_of_points, observed_cloud
from scenegrasp.models.scene_net.decode import ShapeDecoder
from scenegrasp.nocs.frame import NocsFrame
from scenegrasp.predictions import FramePrediction, Grasps, PredictedObject

__all__ = ["Stage1InScene", "stage1_frame"]

log = logging.getLogger(__name__)


@dataclass
class Stage1InScene:
    """The stage-1 decoder and the embeddings it reads (``model_id -> (E,)``)."""

    decoder: ShapeDecoder
    embeddings: Mapping[str, np.ndarray]

    @classmethod
    def load(cls, checkpoint: str | None, embeddings: str | Path) -> Stage1InScene:
        """From a stage-1 checkpoint and an embeddings file; one-line errors name what is
        missing and the command that makes it."""
        from scenegrasp.data.scene_data import load_embeddings, load_embeddings_meta
        from scenegrasp.models.shape_grasp_module import load_shapegrasp_checkpoint

        if not checkpoint:
            raise ConfigError("predictions=stage1 needs stage1.checkpoint=<stage-1 .ckpt>")
        if not Path(str(checkpoint)).is_file():
            raise ConfigError(f"stage1.checkpoint not found: {checkpoint}")
        if not Path(embeddings).is_file():
            raise ConfigError(
                f"no embeddings file {embeddings}: run scenegrasp embed objects "
                f"checkpoint={checkpoint} root=<the scene root> (or set stage1.embeddings)"
            )
        model = load_shapegrasp_checkpoint(str(checkpoint)).model.eval()
        table = load_embeddings(embeddings)
        size = int(model.config.embedding_dim)
        if table and len(next(iter(table.values()))) != size:
            raise ConfigError(
                f"{embeddings} holds {len(next(iter(table.values())))}-d embeddings but "
                f"{checkpoint} decodes {size}-d ones: make them with this checkpoint "
                f"(scenegrasp embed objects checkpoint={checkpoint})"
            )
        made_by = load_embeddings_meta(embeddings).get("checkpoint")
        if made_by and Path(str(made_by)).resolve() != Path(str(checkpoint)).resolve():
            log.warning("%s was made by %s, not by %s: the shapes decode from another "
                        "model's codes", embeddings, made_by, checkpoint)  # fmt: skip
        return cls(model, table)


def stage1_frame(frame: NocsFrame, stage1: Stage1InScene, min_visible_pixels: int = 1,
                 grasp_filter: GraspFilterConfig | None = None) -> FramePrediction:  # fmt: skip
    """The frame's evaluated objects, each decoded by stage 1 at its ground-truth scale and
    placed at its ground-truth pose (module docstring); with ``grasp_filter`` (mode depth) the
    grasps whose hand hits the frame's depth are dropped, as the predictor does.

    Raises:
        ConfigError: an object's model has no embedding (the file was made for another root).
    """
    from scenegrasp.inference.results import canonical_box_size

    gts = evaluated_instances(frame, min_visible_pixels)
    if not gts:
        return FramePrediction(frame.frame_id, [])
    missing = sorted({g.model_id for g in gts} - set(stage1.embeddings))
    if missing:
        raise ConfigError(
            f"frame {frame.frame_id}: no stage-1 embedding for models {missing[:3]}: make the "
            "embeddings for this root (scenegrasp embed objects root=<it>)"
        )
    embedding = torch.from_numpy(np.stack([stage1.embeddings[g.model_id] for g in gts]))
    scales = [float(g.scale or 0.0) for g in gts]  # evaluated objects are posed: scale is set
    scale = torch.tensor(scales, dtype=torch.float32)
    category = torch.tensor([g.class_id for g in gts], dtype=torch.int64)
    with torch.inference_mode():
        out = stage1.decoder.decode(embedding.float(), scale, category)
    scene = None
    if grasp_filter is not None and grasp_filter.mode != "none":
        scene = observed_cloud(frame.depth, frame.intrinsics, grasp_filter)
    objects = []
    for k, gt in enumerate(gts):
        R, t, s = np.asarray(gt.rotation, np.float64), np.asarray(gt.translation), scales[k]
        canonical = out.points[k].double().cpu().numpy()
        points = t + s * canonical @ R.T
        approach = out.approach[k].double().cpu().numpy() @ R.T
        baseline = out.baseline[k].double().cpu().numpy() @ R.T
        width = out.width[k].double().cpu().numpy()
        success = np.clip(out.grasp_prob[k].double().cpu().numpy(), 0.0, 1.0)
        poses = grasp_pose(points, approach, baseline, width)
        if scene is not None and grasp_filter is not None:
            keep = free_of_points(poses, np.maximum(width, 0.0), scene, grasp_filter)
            poses, width, success = poses[keep], width[keep], success[keep]
        objects.append(
            PredictedObject(
                class_id=gt.class_id,
                score=1.0,
                rotation=R,
                translation=t,
                scale=s,
                size=canonical_box_size(canonical),
                points=points,
                points_canonical=canonical,
                grasps=Grasps(poses, np.maximum(width, 0.0), success),
            )
        )
    return FramePrediction(frame.frame_id, objects)
