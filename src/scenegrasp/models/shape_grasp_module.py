"""Stage 1 as a LightningModule: the shape-grasp auto-encoder, its loss, metrics and optimiser.

:class:`ShapeGraspModule` wraps the plain :class:`~scenegrasp.models.shape_grasp_ae.ShapeGraspAE`
(``module.model``) and adds what training needs (REFERENCE section 4):

* ``training_step``: :func:`~scenegrasp.losses.shape_grasp.shape_grasp_loss`, every term logged
  per step as ``train/<key>`` (``train/loss``, ``train/loss_shape``, ``train/loss_grasp``,
  ``train/loss_gs``, ``train/loss_width``, ``train/loss_6dof``, ``train/loss_baseline``,
  ``train/gate_fraction``;
  under DDP ``train/loss`` is the mean over the processes, the other terms rank 0's);
* ``validation_step`` / ``test_step``: ``<split>/loss`` (epoch mean) and the stage-1 metrics
  (:class:`~scenegrasp.metrics.shape_grasp.ShapeGraspMetric`, DDP-synced by torchmetrics)
  logged at the epoch's end as ``<split>/<key>``, ``<split>/<key>/<category>`` per category;
* ``configure_optimizers``: the optimiser and an optional LR scheduler from plain config
  mappings with a ``_target_`` (Hydra style), e.g. ``{"_target_": "torch.optim.Adam",
  "lr": 1e-4}`` and ``{"_target_": "torch.optim.lr_scheduler.StepLR", "step_size": 50,
  "gamma": 0.5}``; the scheduler's learning rate is logged as ``train/lr``.

Only plain containers are saved as hyper-parameters (``hparams.yaml``, the checkpoint's
``hyper_parameters``): no pickled Python objects, so a checkpoint loads with
``torch.load(weights_only=True)``. Every checkpoint also carries a ``"scenegrasp"`` entry with
the model config, ``kind: shape_grasp``, the package version and, when the training task set
it, the run's resolved config.

Loading (files are read by :func:`scenegrasp.utils.checkpoint_io.read_checkpoint`: one-line
errors for unreadable, refused or foreign files): :func:`load_shapegrasp_checkpoint` rebuilds
the module from a checkpoint and, given the model config you expect, refuses one made with
another (:class:`~scenegrasp.utils.checkpoint_io.CheckpointError`, a ``ValueError``, naming
every differing field) or a stage-2 checkpoint (saying so); :func:`load_shapegrasp_weights`
loads a checkpoint's weights into an existing :class:`ShapeGraspAE`, with an error listing the
tensors whose shapes differ. Nothing here mentions a device: Lightning places the module, the
metrics move with it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import lightning.pytorch as pl
from torch import Tensor, nn

import scenegrasp
from scenegrasp.config import dataclass_from_config
from scenegrasp.losses.shape_grasp import ShapeGraspLossConfig, shape_grasp_loss
from scenegrasp.metrics.grasp_prior import CategoryScalePrior
from scenegrasp.metrics.shape_grasp import ShapeGraspMetric
from scenegrasp.models.module_base import build_optimizers, factory_spec, log_scalar, plain_value
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig, ShapeGraspOutput
from scenegrasp.utils.checkpoint_io import (
    CHECKPOINT_KEY,
    SHAPE_KIND,
    CheckpointError,
    read_checkpoint,
    require_stage,
)

__all__ = [
    "CHECKPOINT_KEY",
    "CheckpointError",
    "ShapeGraspModule",
    "check_checkpoint_model_config",
    "checkpoint_model_config",
    "load_shapegrasp_checkpoint",
    "load_shapegrasp_weights",
    "model_config_differences",
    "read_checkpoint",
]

#: Version of the scenegrasp entry of a checkpoint (:data:`CHECKPOINT_KEY`: format version,
#: kind, model config, run config).
CHECKPOINT_FORMAT_VERSION = 1
#: Model-config fields that do not change the network or its weights (not compared on load).
RUNTIME_ONLY_FIELDS = frozenset({"check_inputs"})
DEFAULT_OPTIMIZER: dict[str, Any] = {
    "_target_": "torch.optim.Adam",
    "lr": 1e-4,
    "weight_decay": 0.0,
}
SPLITS = ("train", "val", "test")


# --------------------------------------------------------------------------------------------
# Typed configs
# --------------------------------------------------------------------------------------------


def _model_config(value: ShapeGraspAEConfig | Mapping[str, Any] | None) -> ShapeGraspAEConfig:
    return dataclass_from_config(ShapeGraspAEConfig, value, "model")


def _loss_config(value: ShapeGraspLossConfig | Mapping[str, Any] | None) -> ShapeGraspLossConfig:
    return dataclass_from_config(ShapeGraspLossConfig, value, "loss")


# --------------------------------------------------------------------------------------------
# The module
# --------------------------------------------------------------------------------------------


class ShapeGraspModule(pl.LightningModule):
    """Training wrapper of :class:`ShapeGraspAE`; see the module docstring.

    Args:
        model_config: :class:`ShapeGraspAEConfig` or a mapping of its fields.
        loss_config: :class:`~scenegrasp.losses.shape_grasp.ShapeGraspLossConfig` or a mapping.
        optimizer: ``{"_target_": "torch.optim.Adam", "lr": ..., ...}`` (called with the
            parameters) or a ``functools.partial``; default Adam, lr 1e-4, no weight decay.
        scheduler: the same for an LR scheduler (called with the optimiser), or ``None``.
        scheduler_interval: ``"epoch"`` or ``"step"``: when the scheduler steps.
        metrics: keyword arguments of :class:`ShapeGraspMetric` (``nn_radius``, ``gs_threshold``).
    """

    def __init__(
        self,
        model_config: ShapeGraspAEConfig | Mapping[str, Any] | None = None,
        loss_config: ShapeGraspLossConfig | Mapping[str, Any] | None = None,
        optimizer: Mapping[str, Any] | Callable[..., Any] | None = None,
        scheduler: Mapping[str, Any] | Callable[..., Any] | None = None,
        scheduler_interval: str = "epoch",
        metrics: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(
                f"scheduler_interval must be 'epoch' or 'step', got {scheduler_interval!r}"
            )
        self.model_config = _model_config(model_config)
        self.loss_config = _loss_config(loss_config)
        for name in ("n_width_bins", "max_width"):  # the loss reads the decoder's width bins
            a, b = getattr(self.model_config, name), getattr(self.loss_config, name)
            if a != b:
                raise ValueError(f"loss_config.{name}={b!r} differs from model_config.{name}={a!r}")
        optimizer_spec = factory_spec(optimizer, "optimizer") or dict(DEFAULT_OPTIMIZER)
        scheduler_spec = factory_spec(scheduler, "scheduler")
        metric_kwargs = plain_value(metrics) if metrics is not None else {}
        self.save_hyperparameters(
            {
                "model_config": plain_value(self.model_config),
                "loss_config": plain_value(self.loss_config),
                "optimizer": optimizer_spec,
                "scheduler": scheduler_spec,
                "scheduler_interval": scheduler_interval,
                "metrics": metric_kwargs,
            }
        )
        self.model = ShapeGraspAE(self.model_config)
        self.val_metrics = ShapeGraspMetric(**metric_kwargs)
        self.test_metrics = ShapeGraspMetric(**metric_kwargs)
        # the category x scale prior scored on the same points, logged as <split>/prior_<key>
        self.val_prior_metrics = ShapeGraspMetric(**metric_kwargs)
        self.test_prior_metrics = ShapeGraspMetric(**metric_kwargs)
        #: fitted on the training labels when fitting or testing starts (None: not logged)
        self.grasp_prior: CategoryScalePrior | None = None
        #: the run's resolved config (plain dict), saved into checkpoints; set by the train task
        self.run_config: dict[str, Any] | None = None

    # ---------------------------------------------------------------------------------------
    def forward(
        self, points: Tensor, scale: Tensor, category: Tensor | None = None
    ) -> ShapeGraspOutput:
        """(B, N_in, 3) canonical points, (B,) metric scales (m) and, for a model with a grasp
        prior, (B,) int64 NOCS ids -> :class:`ShapeGraspOutput`."""
        return self.model(points, scale, category)

    def _loss(self, batch: Mapping[str, Any]) -> tuple[ShapeGraspOutput, dict[str, Tensor]]:
        """The decoded batch and the loss terms (``"loss"`` keeps its graph, the rest detached)."""
        category = batch.get("category") if self.model.prior_table is not None else None
        output = self.model(batch["points"], batch["scale"], category)
        result = shape_grasp_loss(output, batch, self.loss_config)
        terms = result.log_dict()
        terms["loss"] = result.loss
        return output, terms

    @staticmethod
    def _batch_size(batch: Mapping[str, Any]) -> int:
        return int(batch["points"].shape[0])

    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor:
        _, losses = self._loss(batch)
        n = self._batch_size(batch)
        # train/loss is averaged over the processes (one all-reduce of a scalar per step): under
        # DDP it is the loss of the global batch, as with one process; the other terms are
        # rank 0's share of the batch.
        self.log("train/loss", log_scalar(losses["loss"]), prog_bar=True, on_step=True,
                 on_epoch=False, batch_size=n, sync_dist=True)  # fmt: skip
        self.log_dict(
            {f"train/{k}": log_scalar(v) for k, v in losses.items() if k != "loss"},
            on_step=True,
            on_epoch=False,
            batch_size=n,
        )
        return losses["loss"]

    def _eval_step(self, batch: Mapping[str, Any], split: str) -> None:
        output, losses = self._loss(batch)
        self.log(
            f"{split}/loss",
            losses["loss"].detach(),
            on_step=False,
            on_epoch=True,
            prog_bar=split == "val",
            batch_size=self._batch_size(batch),
            sync_dist=True,
        )
        output = output.detach()
        self._metrics(split).update(output, batch)
        if self.grasp_prior is not None:
            prior = self.grasp_prior.logit(batch["category"], batch["scale"]).to(output.grasp_logit)
            as_prior = dataclasses.replace(
                output, grasp_logit=prior[:, None].expand_as(output.grasp_logit)
            )
            self._prior_metrics(split).update(as_prior, batch)

    def _fit_grasp_prior(self) -> None:
        """The category x scale prior of the datamodule's training labels, once; also the
        model's prior table (``grasp_prior=category_scale``) unless it is already filled (a
        loaded or resumed checkpoint carries it)."""
        table = self.model.prior_table
        need_table = table is not None and not table.is_fitted()
        if self.grasp_prior is not None and not need_table:
            return
        datamodule = getattr(self._trainer, "datamodule", None) if self._trainer else None
        make = getattr(datamodule, "_dataset", None)
        train = make("train") if callable(make) else None
        if train is None or not hasattr(train, "label_summaries"):
            return
        labels = list(train.label_summaries())
        if self.grasp_prior is None:
            self.grasp_prior = CategoryScalePrior.fit(labels)
        if need_table:
            bins = self.model_config.grasp_prior_bins
            self.model.set_grasp_prior(CategoryScalePrior.fit(labels, n_bins=bins))

    def on_fit_start(self) -> None:
        self._fit_grasp_prior()

    def on_test_start(self) -> None:
        self._fit_grasp_prior()

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, "val")

    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self._eval_step(batch, "test")

    def _metrics(self, split: str) -> ShapeGraspMetric:
        return self.val_metrics if split == "val" else self.test_metrics

    def _prior_metrics(self, split: str) -> ShapeGraspMetric:
        return self.val_prior_metrics if split == "val" else self.test_prior_metrics

    def _log_metrics(self, split: str) -> None:
        metric = self._metrics(split)
        if not metric.update_called:  # e.g. limit_val_batches=0
            return
        values = metric.compute()  # synced across processes by torchmetrics
        self.log_dict({f"{split}/{k}": log_scalar(v) for k, v in values.items()}, sync_dist=False)
        metric.reset()
        prior = self._prior_metrics(split)
        if prior.update_called:
            values = prior.compute()
            self.log_dict({f"{split}/prior_{k}": log_scalar(v) for k, v in values.items()
                           if k.startswith("gs_")}, sync_dist=False)  # fmt: skip
            prior.reset()

    def on_validation_epoch_end(self) -> None:
        self._log_metrics("val")

    def on_test_epoch_end(self) -> None:
        self._log_metrics("test")

    # ---------------------------------------------------------------------------------------
    def configure_optimizers(self) -> Any:
        return build_optimizers(self.parameters(), self.hparams["optimizer"],
                                self.hparams["scheduler"], self.hparams["scheduler_interval"])  # fmt: skip

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[CHECKPOINT_KEY] = {
            "format_version": CHECKPOINT_FORMAT_VERSION,
            "scenegrasp_version": scenegrasp.__version__,
            "kind": SHAPE_KIND,
            "model_config": plain_value(self.model_config),
            "run_config": self.run_config,
        }


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def checkpoint_model_config(ckpt: Mapping[str, Any], source: str = "checkpoint") -> dict[str, Any]:
    """The model config saved in a checkpoint (a plain dict of :class:`ShapeGraspAEConfig` fields)."""
    entry = ckpt.get(CHECKPOINT_KEY)
    if isinstance(entry, Mapping) and isinstance(entry.get("model_config"), Mapping):
        return dict(entry["model_config"])
    hparams = ckpt.get("hyper_parameters")
    if isinstance(hparams, Mapping) and isinstance(hparams.get("model_config"), Mapping):
        return dict(hparams["model_config"])
    raise CheckpointError(
        f"{source} has no model config (no 'scenegrasp' entry or hyper-parameter model_config): "
        "not a stage-1 checkpoint written by scenegrasp training (scenegrasp train shapegrasp)"
    )


def _normalised_fields(config: ShapeGraspAEConfig | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(config, ShapeGraspAEConfig):
        values = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    else:
        defaults = {f.name: f.default for f in dataclasses.fields(ShapeGraspAEConfig)}
        values = {**defaults, **plain_value(config)}  # fields a checkpoint predates take defaults

    def norm(v: Any) -> Any:
        return tuple(norm(x) for x in v) if isinstance(v, (list, tuple)) else v

    return {k: norm(v) for k, v in values.items() if k not in RUNTIME_ONLY_FIELDS}


def model_config_differences(
    saved: ShapeGraspAEConfig | Mapping[str, Any], expected: ShapeGraspAEConfig | Mapping[str, Any]
) -> list[str]:
    """One line per differing field: ``"decoder_widths: checkpoint (512, 1024), expected (64,)"``.

    Fields in :data:`RUNTIME_ONLY_FIELDS` are ignored; fields missing from a mapping take
    :class:`ShapeGraspAEConfig`'s defaults.
    """
    a, b = _normalised_fields(saved), _normalised_fields(expected)
    lines = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key, "<missing>"), b.get(key, "<missing>")
        if va != vb and not (isinstance(va, (int, float)) and isinstance(vb, (int, float))
                             and not isinstance(va, bool) and float(va) == float(vb)):  # fmt: skip
            lines.append(f"{key}: checkpoint {va!r}, expected {vb!r}")
    return lines


def check_checkpoint_model_config(
    ckpt: Mapping[str, Any],
    expected: ShapeGraspAEConfig | Mapping[str, Any],
    source: str = "checkpoint",
) -> None:
    """Raise :class:`CheckpointError` (a ``ValueError``) naming every field where the
    checkpoint's model config differs, or saying that it is a stage-2 checkpoint."""
    require_stage(ckpt, SHAPE_KIND, source)
    diff = model_config_differences(checkpoint_model_config(ckpt, source), expected)
    if diff:
        raise CheckpointError(
            f"{source} was trained with a different model config ({len(diff)} field"
            f"{'s' if len(diff) > 1 else ''} differ): " + "; ".join(diff)
        )


def load_shapegrasp_checkpoint(
    path: str | os.PathLike[str],
    expected_model_config: ShapeGraspAEConfig | Mapping[str, Any] | None = None,
    map_location: Any = "cpu",
    *,
    what: str = "checkpoint",
) -> ShapeGraspModule:
    """Rebuild a :class:`ShapeGraspModule` from a checkpoint written by training.

    Args:
        path: a ``.ckpt`` file.
        expected_model_config: when given, the checkpoint's model config must match it (except
            :data:`RUNTIME_ONLY_FIELDS`), else ``ValueError`` naming the fields that differ.
        map_location: where the tensors are loaded (``"cpu"``; the module can be moved later).
        what: how the file is named in messages (e.g. ``"shape_checkpoint"``).

    Returns:
        the module in eval mode, its hyper-parameters those of the checkpoint.

    Raises:
        CheckpointError: unreadable or refused (:func:`~scenegrasp.utils.checkpoint_io.
            read_checkpoint`), a stage-2 checkpoint, no or an unusable saved config, other
            sizes than ``expected_model_config`` or than its own saved config.
    """
    ckpt = read_checkpoint(path, map_location, what=what)
    source = f"{what} {path}" if what else str(path)
    require_stage(ckpt, SHAPE_KIND, source)
    if expected_model_config is not None:
        check_checkpoint_model_config(ckpt, expected_model_config, source)
    hparams = ckpt.get("hyper_parameters")
    if not isinstance(hparams, Mapping):
        hparams = {"model_config": checkpoint_model_config(ckpt, source)}
    known = {
        "model_config",
        "loss_config",
        "optimizer",
        "scheduler",
        "scheduler_interval",
        "metrics",
    }
    try:
        module = ShapeGraspModule(**{k: v for k, v in hparams.items() if k in known})
    except (TypeError, ValueError) as exc:  # ConfigError too: fields this version lacks
        raise CheckpointError(
            f"{source}: its saved hyper-parameters do not build a shape-grasp module "
            f"({_one_line(exc)}); it was written by another scenegrasp version or edited"
        ) from None
    _load_state(module, ckpt["state_dict"], source)
    entry = ckpt.get(CHECKPOINT_KEY)
    if isinstance(entry, Mapping):
        module.run_config = entry.get("run_config")
    return module.eval()


def load_shapegrasp_weights(
    model: ShapeGraspAE, path: str | os.PathLike[str], map_location: Any = "cpu"
) -> ShapeGraspAE:
    """Load a training checkpoint's auto-encoder weights into ``model`` (an existing network).

    Raises:
        CheckpointError: unreadable, a stage-2 checkpoint, or the checkpoint's network has
            other sizes than ``model`` (the message gives the differing config fields and
            tensor shapes) or other parameters.
    """
    ckpt = read_checkpoint(path, map_location)
    source = str(path)
    require_stage(ckpt, SHAPE_KIND, source)
    prefix = "model."
    state = {k[len(prefix) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(prefix)}
    if not state:
        raise CheckpointError(f"{source} holds no auto-encoder weights (no '{prefix}*' tensors)")
    try:
        saved_config = checkpoint_model_config(ckpt, source)
    except ValueError:
        saved_config = None
    if saved_config is not None and isinstance(getattr(model, "config", None), ShapeGraspAEConfig):
        diff = model_config_differences(saved_config, model.config)
        if diff:
            detail = _shape_mismatches(model, state)
            raise CheckpointError(
                f"{source} does not fit this model: "
                + "; ".join(diff)
                + (f" (tensors: {'; '.join(detail[:6])})" if detail else "")
            )
    _load_state(model, state, source)
    return model


def _shape_mismatches(module: nn.Module, state: Mapping[str, Tensor]) -> list[str]:
    own = module.state_dict()
    return [
        f"{k}: checkpoint {tuple(v.shape)}, model {tuple(own[k].shape)}"
        for k, v in state.items()
        if k in own and tuple(own[k].shape) != tuple(v.shape)
    ]


def _load_state(module: nn.Module, state: Mapping[str, Tensor], source: str) -> None:
    own = module.state_dict()
    problems = _shape_mismatches(module, state)
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if problems or missing or unexpected:
        parts = []
        if problems:
            parts.append("shape mismatches: " + "; ".join(problems[:8]))
        if missing:
            parts.append(f"missing from the checkpoint: {_few(missing)}")
        if unexpected:
            parts.append(f"not in the model: {_few(unexpected)}")
        raise CheckpointError(f"cannot load the weights of {source}: " + " | ".join(parts))
    module.load_state_dict(state, strict=True)


def _one_line(exc: BaseException, limit: int = 300) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _few(names: Iterable[str], n: int = 6) -> str:
    names = list(names)
    more = f" (+{len(names) - n} more)" if len(names) > n else ""
    return ", ".join(names[:n]) + more
