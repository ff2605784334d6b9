"""Stage 2 as a LightningModule: SceneGrasp-Net, its loss, LR schedule and validation pose mAP.

:class:`SceneGraspModule` wraps :class:`~scenegrasp.models.scene_net.network.SceneGraspNet`
(``module.net``) and adds what training needs (REFERENCE section 5):

* ``training_step``: :func:`~scenegrasp.losses.scene.scene_loss`, logged per step as
  ``train/loss``, ``train/loss_heatmap``, ..., ``train/pose_rotation`` (unweighted parts);
* ``validation_step`` / ``test_step``: the same terms as ``<split>/<term>`` (epoch means) and,
  with ``val_pose_map``, the NOCS pose mAP (:class:`~scenegrasp.metrics.pose_metric.
  PoseMAP`) of the detections of :func:`~scenegrasp.models.scene_net.decode.decode_batch`
  against the batch's ``gt_*`` instance table, logged at the epoch's end as
  ``<split>/iou50``, ``<split>/10deg10cm``, ... No shape is decoded: a detection's box is a
  cube of diagonal ``scale`` (so IoU is approximate; the deg/cm pose metrics are exact);
  always, the diagnostics of :class:`~scenegrasp.metrics.scene_diagnostics.SceneDiagnostics`
  (median pose errors at the GT cells and at the decoded peaks beside a constant guess,
  detection recall and precision at 10 px, class accuracy at the GT centres and the peaks) as
  ``<split>/gtcell_t_z_cm``, ``<split>/det_recall``, ``<split>/det_class_recall``...;
* ``configure_optimizers``: optimiser and scheduler from plain ``_target_`` mappings (as
  stage 1); :class:`WarmupPolynomialLR` (linear warm-up, then ``(1 - p)^power``) gets its
  ``total_steps`` (``null``) from the trainer and ``warmup_epochs`` turned into steps.

Hyper-parameters are plain containers; every checkpoint carries a ``"scenegrasp"`` entry with
the network config (``model_config``) and the run's config, so :func:`load_scene_weights`
(``init_from``: weights only) and resuming can refuse a checkpoint of another network, naming
the differing fields and tensors. Files are read by :func:`scenegrasp.utils.checkpoint_io.
read_checkpoint` (one-line :class:`~scenegrasp.utils.checkpoint_io.CheckpointError` for an
unreadable or refused file), and a stage-1 checkpoint given in a stage-2 one's place is named
as such.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch import Tensor

import scenegrasp
from scenegrasp.config import dataclass_from_config
from scenegrasp.losses.scene import SceneLossConfig, scene_loss
from scenegrasp.metrics.pose_map import GTFrame, GTObject
from scenegrasp.metrics.pose_metric import PoseMAP, scalar_metrics
from scenegrasp.metrics.scene_diagnostics import SceneDiagnostics
from scenegrasp.models.lr_schedule import WarmupPolynomialLR
from scenegrasp.models.module_base import build_optimizers, factory_spec, log_scalar, plain_value
from scenegrasp.models.scene_checkpoint import (
    _net_config,
    check_scene_checkpoint_config,
    load_scene_net,
    load_scene_weights,
    net_config_differences,
)
from scenegrasp.models.scene_net.decode import Detections, decode_batch
from scenegrasp.models.scene_net.network import (
    SceneGraspNet,
    SceneGraspNetConfig,
)
from scenegrasp.models.shape_grasp_module import CHECKPOINT_KEY
from scenegrasp.predictions import FramePrediction, PredictedObject
from scenegrasp.utils.checkpoint_io import (
    SCENE_KIND,
)

__all__ = [
    "SceneGraspModule",
    "WarmupPolynomialLR",
    "check_scene_checkpoint_config",
    "gt_frames_from_batch",
    "load_scene_net",
    "load_scene_weights",
    "net_config_differences",
    "predictions_from_detections",
]

log = logging.getLogger(__name__)


CHECKPOINT_FORMAT_VERSION = 1


DEFAULT_OPTIMIZER: dict[str, Any] = {"_target_": "torch.optim.Adam", "lr": 6e-4}


#: Canonical extents of the box a detection without a decoded shape gets: a unit-diagonal cube.
CUBE_SIZE = np.full(3, 1.0 / math.sqrt(3.0))


def gt_frames_from_batch(batch: Mapping[str, Any]) -> list[GTFrame]:
    """The batch's padded ``gt_*`` instance tables (B, M, ...) as one :class:`GTFrame` per image.

    The evaluation rotation is ``gt_rotation_raw`` (symmetric objects are handled by the
    metric); a NaN ``gt_size`` becomes the unit-diagonal cube.
    """
    valid = batch["gt_valid"].bool().cpu().numpy()
    arrays = {k: batch[f"gt_{k}"].detach().cpu().numpy() for k in
              ("class_id", "rotation_raw", "translation", "scale", "size", "handle_visible")}  # fmt: skip
    ids = batch.get("frame_id") or [str(i) for i in range(valid.shape[0])]
    frames = []
    for b in range(valid.shape[0]):
        objects = []
        for m in np.flatnonzero(valid[b]):
            size = arrays["size"][b, m].astype(np.float64)
            hv = int(arrays["handle_visible"][b, m])
            objects.append(GTObject(
                class_id=int(arrays["class_id"][b, m]),
                rotation=arrays["rotation_raw"][b, m].astype(np.float64),
                translation=arrays["translation"][b, m].astype(np.float64),
                scale=float(arrays["scale"][b, m]),
                size=size if np.isfinite(size).all() else CUBE_SIZE.copy(),
                handle_visible=None if hv < 0 else bool(hv),
            ))  # fmt: skip
        frames.append(GTFrame(str(ids[b]), objects))
    return frames


def predictions_from_detections(
    detections: Sequence[Detections], frame_ids: Sequence[str]
) -> list[FramePrediction]:
    """One :class:`FramePrediction` per image; each object's box is :data:`CUBE_SIZE` x scale."""
    frames = []
    for det, frame_id in zip(detections, frame_ids, strict=True):
        d = det.to("cpu")
        objects = [
            PredictedObject(
                class_id=int(d.class_id[k]),
                score=float(d.score[k]),
                rotation=d.rotation[k].double().numpy(),
                translation=d.translation[k].double().numpy(),
                scale=float(d.scale[k]),
                size=CUBE_SIZE.copy(),
            )
            for k in range(len(d))
        ]
        frames.append(FramePrediction(str(frame_id), objects))
    return frames


class SceneGraspModule(pl.LightningModule):
    """Training wrapper of :class:`SceneGraspNet`; see the module docstring.

    Args:
        net_config: :class:`SceneGraspNetConfig` or a mapping of its fields (``None``: paper).
        loss_config: :class:`~scenegrasp.losses.scene.SceneLossConfig` or a mapping.
        optimizer: ``{"_target_": "torch.optim.Adam", "lr": 6e-4, ...}``; default Adam 6e-4.
        scheduler: the same for an LR scheduler, or ``None``. For :class:`WarmupPolynomialLR`
            ``total_steps: null`` is the trainer's estimated optimiser steps and
            ``warmup_epochs`` (instead of ``warmup_steps``) is converted into steps.
        scheduler_interval: ``"step"`` or ``"epoch"``.
        val_pose_map: compute the pose mAP in validation and test.
        decode: keyword arguments of :func:`decode_batch` (``threshold``, ``min_distance``,
            ``max_peaks``, ``class_window``).
        shape_checkpoint: a stage-1 checkpoint (kept in the hyper-parameters for decoding
            shapes later; not used in training).
    """

    def __init__(
        self,
        net_config: SceneGraspNetConfig | Mapping[str, Any] | None = None,
        loss_config: SceneLossConfig | Mapping[str, Any] | None = None,
        optimizer: Mapping[str, Any] | Callable[..., Any] | None = None,
        scheduler: Mapping[str, Any] | Callable[..., Any] | None = None,
        scheduler_interval: str = "step",
        val_pose_map: bool = False,
        decode: Mapping[str, Any] | None = None,
        shape_checkpoint: str | None = None,
    ) -> None:
        super().__init__()
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(
                f"scheduler_interval must be 'epoch' or 'step', got {scheduler_interval!r}"
            )
        self.model_config = _net_config(net_config)
        self.loss_config = dataclass_from_config(SceneLossConfig, loss_config, "loss")
        self.save_hyperparameters(
            {
                "net_config": plain_value(self.model_config),
                "loss_config": plain_value(self.loss_config),
                "optimizer": factory_spec(optimizer, "optimizer") or dict(DEFAULT_OPTIMIZER),
                "scheduler": factory_spec(scheduler, "scheduler"),
                "scheduler_interval": scheduler_interval,
                "val_pose_map": bool(val_pose_map),
                "decode": plain_value(decode) if decode is not None else {},
                "shape_checkpoint": None if shape_checkpoint is None else str(shape_checkpoint),
            }
        )
        self.net = SceneGraspNet(self.model_config)
        #: pose errors at the GT cells / decoded peaks / a constant guess, detection recall
        window = int(self.hparams["decode"].get("class_window", 2))
        self._diagnostics = {
            split: SceneDiagnostics(self.model_config.rotation, class_window=window)
            for split in ("val", "test")
        }
        self.val_pose = PoseMAP() if val_pose_map else None
        self.test_pose = PoseMAP() if val_pose_map else None
        #: the run's resolved config (plain dict), saved into checkpoints; set by the train task
        self.run_config: dict[str, Any] | None = None
        #: the camera of the first training batch ``{fx, fy, cx, cy, width, height}``, saved
        #: into checkpoints so the predictor can resample other cameras into it
        self.train_camera: dict[str, float] | None = None

    # ---------------------------------------------------------------------------------------
    def forward(self, rgb: Tensor, depth: Tensor) -> dict[str, Tensor]:
        """(B, 3, H, W) RGB in [0, 1], (B, 1, H, W) depth (m) -> the network's output maps."""
        return self.net(rgb, depth)

    def _loss(self, batch: Mapping[str, Any]) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        outputs = self.net(batch["rgb"], batch["depth"])
        prior = self.net.scale_prior if self.net.uses_scale_prior else None
        terms = scene_loss(outputs, batch, self.loss_config, self.model_config.rotation,
                           self.model_config.pose_encoding, prior)  # fmt: skip
        return outputs, terms

    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor:
        if self.train_camera is None:
            self.train_camera = camera_of_batch(batch)
        _, terms = self._loss(batch)
        n = int(batch["rgb"].shape[0])
        # averaged over DDP processes (one reduction per step): the logged loss is the run's
        self.log("train/loss", log_scalar(terms["loss"]), prog_bar=True, on_step=True,
                 on_epoch=False, batch_size=n, sync_dist=True)  # fmt: skip
        self.log_dict({f"train/{k}": log_scalar(v) for k, v in terms.items() if k != "loss"},
                      on_step=True, on_epoch=False, batch_size=n)  # fmt: skip
        return terms["loss"]

    def _eval_step(self, batch: Mapping[str, Any], split: str) -> None:
        outputs, terms = self._loss(batch)
        n = int(batch["rgb"].shape[0])
        self.log(f"{split}/loss", log_scalar(terms["loss"]), on_step=False, on_epoch=True,
                 prog_bar=split == "val", batch_size=n, sync_dist=True)  # fmt: skip
        self.log_dict({f"{split}/{k}": log_scalar(v) for k, v in terms.items() if k != "loss"},
                      on_step=False, on_epoch=True, batch_size=n, sync_dist=True)  # fmt: skip
        detached = {k: v.detach() for k, v in outputs.items()}
        anchor = self.net.pose_decoding(batch["depth"], batch["intrinsics"])
        detections = decode_batch(detached, self.model_config.rotation,
                                  anchor=anchor, **self.hparams["decode"])  # fmt: skip
        self._diagnostics[split].update(detached, batch, detections, anchor)
        metric = self._pose_metric(split)
        if metric is not None:
            gt = gt_frames_from_batch(batch)
            metric.update(predictions_from_detections(detections, [g.frame_id for g in gt]), gt)

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, "val")

    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, "test")

    def _pose_metric(self, split: str) -> PoseMAP | None:
        return self.val_pose if split == "val" else self.test_pose

    def _log_pose(self, split: str) -> None:
        diagnostics = self._diagnostics[split]
        if diagnostics.update_called:
            values = diagnostics.compute()
            self.log_dict({f"{split}/{k}": v for k, v in values.items()}, sync_dist=False)
            diagnostics.reset()
        metric = self._pose_metric(split)
        if metric is None or not metric.update_called:
            return
        values = scalar_metrics(metric.compute())
        values.pop("num_frames", None)
        values.pop("num_missing_frames", None)
        self.log_dict({f"{split}/{k}": v for k, v in values.items()}, sync_dist=False)
        metric.reset()

    def on_fit_start(self) -> None:
        datamodule = getattr(self.trainer, "datamodule", None)
        dataset = getattr(datamodule, "datasets", {}).get("train")
        self._fit_embedding_mean(dataset)
        if not self.net.uses_scale_prior or self.net.scale_prior_fitted:
            return  # absolute scales, or resumed / initialised from a checkpoint
        if dataset is None or not hasattr(dataset, "instance_scales"):
            raise RuntimeError(
                "the class_prior scale encoding is fitted on the SceneDataModule's training "
                "split, and this fit has none: train with it, or set "
                "scene_net.config.scale_encoding=apparent"
            )
        classes, scales = dataset.instance_scales()
        self.net.fit_scale_prior(torch.from_numpy(classes), torch.from_numpy(scales))
        log.info("scale prior per class (m, median of %d training objects): %s", len(scales),
                 [round(float(v), 3) for v in self.net.scale_prior])  # fmt: skip

    def _fit_embedding_mean(self, dataset: Any) -> None:
        """The embedding channels' origin, from the training split (a fresh network only)."""
        if (self.model_config.embedding_start == "random" or self.net.embedding_mean_fitted
                or not hasattr(dataset, "instance_embeddings")):  # fmt: skip
            return
        classes, codes = dataset.instance_embeddings()
        if codes.shape[0] == 0 or codes.shape[1] != self.model_config.embedding_dim:
            return  # no embedding targets: the embedding loss is 0 and the mean stays 0
        self.net.fit_embedding_mean(torch.from_numpy(codes), torch.from_numpy(classes))
        log.info("embedding mean fitted on %d training objects (mean |code| %.4f)", len(codes),
                 float(self.net.embedding_mean.abs().mean()))  # fmt: skip

    def on_validation_epoch_end(self) -> None:
        self._log_pose("val")

    def on_test_epoch_end(self) -> None:
        self._log_pose("test")

    # ---------------------------------------------------------------------------------------
    def _scheduler_spec(self) -> dict[str, Any] | None:
        """The scheduler spec with ``total_steps: null`` / ``warmup_epochs`` resolved."""
        spec = self.hparams["scheduler"]
        if spec is None:
            return None
        spec = dict(spec)
        if not str(spec["_target_"]).endswith("WarmupPolynomialLR"):
            return spec
        trainer = self.trainer
        total = int(trainer.estimated_stepping_batches)
        if spec.get("total_steps") is None:
            spec["total_steps"] = max(total, 1)
        if "warmup_epochs" in spec:
            epochs = float(spec.pop("warmup_epochs") or 0.0)
            # an epoch's optimizer steps (estimated_stepping_batches has set up the loader);
            # not total / max_epochs, which max_steps can cut short
            batches = float(trainer.num_training_batches)
            per_epoch = batches / max(trainer.accumulate_grad_batches, 1)
            if not math.isfinite(per_epoch):  # an iterable loader without a length
                per_epoch = total / max(int(trainer.max_epochs or 1), 1)
            spec["warmup_steps"] = min(round(epochs * per_epoch), spec["total_steps"])
        return spec

    def configure_optimizers(self) -> Any:
        return build_optimizers(self.parameters(), self.hparams["optimizer"],
                                self._scheduler_spec(), self.hparams["scheduler_interval"])  # fmt: skip

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[CHECKPOINT_KEY] = {
            "format_version": CHECKPOINT_FORMAT_VERSION,
            "scenegrasp_version": scenegrasp.__version__,
            "kind": SCENE_KIND,
            "model_config": plain_value(self.model_config),
            "run_config": self.run_config,
            "train_camera": self.train_camera,
        }

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        entry = checkpoint.get(CHECKPOINT_KEY)
        camera = entry.get("train_camera") if isinstance(entry, Mapping) else None
        if isinstance(camera, Mapping):
            self.train_camera = {k: float(v) for k, v in camera.items()}


def camera_of_batch(batch: Mapping[str, Any]) -> dict[str, float] | None:
    """``{fx, fy, cx, cy, width, height}`` of a batch's first frame (``intrinsics`` (B, 3, 3)
    and ``rgb`` (B, 3, H, W)), or ``None`` when the batch has no intrinsics."""
    K = batch.get("intrinsics")
    if not isinstance(K, Tensor) or K.ndim != 3:
        return None
    k = K[0].detach().double().cpu()
    height, width = (int(x) for x in batch["rgb"].shape[-2:])
    return {"fx": float(k[0, 0]), "fy": float(k[1, 1]), "cx": float(k[0, 2]),
            "cy": float(k[1, 2]), "width": float(width), "height": float(height)}  # fmt: skip
