"""``scenegrasp train scenegrasp``: fit SceneGrasp-Net (stage 2), test its best checkpoint.

:func:`train_scenegrasp` is the whole task, a pure function of its config (``conf/
train_scenegrasp.yaml``), built from the stage-1 task's pieces (:mod:`scenegrasp.training.
train`: checkpoint resolution, resume checks, loggers, callbacks, the fit summary). It seeds
everything, instantiates the :class:`~scenegrasp.data.scene_data.SceneDataModule` (``data``),
the :class:`~scenegrasp.models.scene_module.SceneGraspModule` (``model``, with the network of
``scene_net.config`` and the ``loss``), loggers, callbacks and the Trainer, optionally loads
``init_from`` weights, fits, tests the best checkpoint and writes into the run folder::

    config.yaml               the resolved config
    checkpoints/last.ckpt     after every validation (what ckpt_path=last resumes from)
    checkpoints/epochNNN-stepNNNNNN.ckpt   the best by callbacks.model_checkpoint.monitor
    csv/metrics.csv           train/*, val/*, test/* (logger=csv)
    metrics.json              the test metrics of the best checkpoint, its path, steps, epochs

Resuming works as in stage 1 (the same command with ``hydra.run.dir=<run folder>``): a
checkpoint of another network config is refused naming the differing fields.

``init_from=<ckpt>`` (e.g. ``experiment=finetune_real``) loads a stage-2 checkpoint's network
weights only (no optimiser, schedule or step count) before a NEW run; a run that resumes from
its own ``last.ckpt`` ignores it (the checkpoint holds the fine-tuned weights already).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import ConfigError
from scenegrasp.training.engine import (
    RunSummary,
    _checkpoint_dir,
    build_callbacks,
    build_loggers,
    check_optimized_metric,
    check_resume,
    fit_and_test,
    raise_config_error,
    resolve_ckpt_path,
)
from scenegrasp.training.tracking import finish_wandb, log_run_outputs
from scenegrasp.utils.io import resolved_container, write_json_atomic, write_resolved_config

log = logging.getLogger(__name__)

__all__ = ["build_scenegrasp", "train_scenegrasp"]


def _check_config(cfg: DictConfig) -> None:
    """Fail early, with the fix named, on a missing root, mismatched embedding sizes or frames
    the network cannot take."""
    root = cfg.data.get("root")
    if root is not None and not Path(str(root)).is_dir():
        raise ConfigError(
            f"scene root not found: data.root={root}; make one with `scenegrasp generate "
            "scenes` or point data.root at a NOCS root"
        )
    net_dim = int(cfg.scene_net.config.embedding_dim)
    data_dim = int((cfg.data.get("target") or {}).get("embedding_dim", 128))
    if net_dim != data_dim:
        raise ConfigError(
            f"scene_net.config.embedding_dim={net_dim} differs from data.target.embedding_dim="
            f"{data_dim} (the stage-1 embedding size): set both to the same value"
        )
    if root is not None:
        _check_frame_sizes(cfg, Path(str(root)))


def _frame_size(split_dir: Path) -> tuple[int, int, Path] | None:
    """``(width, height, color image)`` of the first frame found in a split folder (only its
    header is read), or ``None`` (no frame: the datamodule names that)."""
    from PIL import Image

    color = next(iter(split_dir.glob("*/*_color.png")), None)
    if color is None:
        return None
    try:
        with Image.open(color) as image:
            width, height = image.size
    except OSError:
        return None
    return int(width), int(height), color


def _check_frame_sizes(cfg: DictConfig, root: Path) -> None:
    """Each split's frames (its first one) fit the network and the targets: W and H multiples
    of the trunk's output stride (32) and of ``data.target.stride``, checked before anything is
    built (the network's own check would only fire in the first training step)."""
    from scenegrasp.data.scene_targets import SceneTargetConfig
    from scenegrasp.models.scene_net.network import SIZE_DIVISOR

    target = cfg.data.get("target") or {}
    stride = target.get("stride", SceneTargetConfig.stride)
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        return  # SceneTargetConfig names a bad stride
    multiple = math.lcm(SIZE_DIVISOR, stride)
    roles = ["train", "val"] + (["test"] if cfg.get("test", True) else [])
    for role in roles:
        split = cfg.data.get(f"{role}_split")
        if not split:
            continue
        split_dir = root / str(split)
        if not split_dir.is_dir():
            present = sorted(p.name for p in root.iterdir() if p.is_dir())
            raise ConfigError(
                f"data.{role}_split={split}: no folder {split_dir} in data.root={root} (its "
                f"folders: {', '.join(present) or 'none'}); give one of them"
                + ("" if role == "train" else f", or data.{role}_split=null to skip it")
            )
        found = _frame_size(split_dir)
        if found is None:
            continue
        width, height, color = found
        if width % multiple or height % multiple:
            raise ConfigError(
                f"data.root={root}: the {split} frames are {width} x {height} (W x H, e.g. "
                f"{color.relative_to(root)}), but SceneGrasp-Net needs W and H "
                f"multiples of {multiple} (its output stride {SIZE_DIVISOR}, data.target.stride "
                f"{stride}): generate the scenes at such a size (e.g. scenes=tiny "
                "scenes.config.intrinsics.height=128 scenes.config.intrinsics.cy=63.5) or crop "
                "or pad the frames"
            )


def _init_weights(module: Any, path: Any) -> None:
    from scenegrasp.models.scene_module import load_scene_weights

    try:
        load_scene_weights(module.net, Path(str(path)).expanduser())
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError(f"init_from={path}: {exc}") from exc
    log.info("network weights initialised from %s", path)


def build_scenegrasp(cfg: DictConfig) -> tuple[Any, Any]:
    """The :class:`SceneDataModule` (``data``) and the :class:`SceneGraspModule` (``model``, the
    network of ``scene_net.config``, the ``loss``) of ``cfg``, carrying the resolved config."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        datamodule = instantiate(cfg.data)
    except InstantiationException as exc:
        raise_config_error("data", exc)
        raise
    try:
        module = instantiate(
            cfg.model,
            net_config=OmegaConf.to_container(cfg.scene_net.config, resolve=True),
            loss_config=OmegaConf.to_container(cfg.loss, resolve=True),
            _recursive_=False,
        )
    except InstantiationException as exc:
        raise_config_error("model, scene_net.config or loss", exc)
        raise
    module.run_config = resolved_container(cfg)
    return datamodule, module


def _check_embeddings(datamodule: Any) -> None:
    """Read ``data.embeddings_path`` now (it is read once, and would be at setup anyway): a
    missing or malformed file is a one-line error before the Trainer starts."""
    if getattr(datamodule, "embeddings_path", None) is None:
        return
    try:
        datamodule.embeddings  # noqa: B018 (the property reads and keeps the file)
    except (OSError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"data.embeddings_path: {' '.join(str(exc).split())}") from exc


def train_scenegrasp(cfg: DictConfig) -> RunSummary:
    """Fit SceneGrasp-Net from ``cfg`` and test its best checkpoint.

    Returns:
        what ``metrics.json`` holds (as :func:`~scenegrasp.training.train.train_shapegrasp`):
        ``test``, ``best_checkpoint``, ``last_checkpoint``, ``monitor``, ``best_score``,
        ``global_step``, ``epochs``, ``resumed_from``, ``init_from``, ``run_dir``.
    """
    import lightning.pytorch as pl
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    from scenegrasp.models.scene_module import check_scene_checkpoint_config

    run_dir = Path(str(cfg.paths.output_dir)).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, run_dir / "config.yaml")
    run_config = resolved_container(cfg)
    _check_config(cfg)
    pl.seed_everything(int(cfg.seed), workers=True)

    datamodule, module = build_scenegrasp(cfg)
    _check_embeddings(datamodule)

    ckpt_path = resolve_ckpt_path(cfg.get("ckpt_path"), _checkpoint_dir(cfg, run_dir))
    resume_step = None
    if ckpt_path is not None:
        resume_step = check_resume(ckpt_path, module, run_config, check_scene_checkpoint_config)
    init_from = cfg.get("init_from")
    if init_from and ckpt_path is None:
        _init_weights(module, init_from)

    loggers = build_loggers(cfg.get("logger"), run_dir, resume_step)
    callbacks = build_callbacks(cfg.get("callbacks"))
    try:
        trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    except InstantiationException as exc:  # e.g. trainer.max_epochs=-5
        raise_config_error("trainer", exc)
        raise
    exit_code = 1
    try:
        test_enabled = bool(cfg.get("test", True) and cfg.data.get("test_split"))
        summary = fit_and_test(cfg, trainer, module, datamodule, run_config, run_dir, ckpt_path,
                               test_enabled)  # fmt: skip
        summary["init_from"] = None if not init_from or ckpt_path else str(init_from)
        test = summary["test"]
        if trainer.is_global_zero:
            write_json_atomic(run_dir / "metrics.json", summary)
            log_run_outputs(trainer.loggers, run_dir, summary)
        check_optimized_metric(summary)
        exit_code = 0
    finally:
        finish_wandb(loggers, exit_code)
    log.info("test metrics: %s", test)
    return summary
