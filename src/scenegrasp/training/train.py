"""``scenegrasp train shapegrasp``: fit the stage-1 shape-grasp auto-encoder, test its best checkpoint.

:func:`train_shapegrasp` is the whole task, a pure function of its config (``conf/
train_shapegrasp.yaml``); the CLI only composes the config and calls it. It seeds everything
(``seed``), instantiates the datamodule (``data``), the :class:`~scenegrasp.models.
shape_grasp_module.ShapeGraspModule` (``model``, with ``loss``), the loggers (``logger``), the
callbacks (``callbacks``) and the Trainer (``trainer``), fits, tests the best checkpoint and
writes into the run folder (``paths.output_dir``)::

    config.yaml               the resolved config (the only saved config: no pickles)
    checkpoints/last.ckpt     after every validation: what a resumed run starts from
    checkpoints/epochNNN-stepNNNNNN.ckpt   the best by val/chamfer (callbacks.model_checkpoint)
    csv/metrics.csv           train/*, val/*, test/* per step (logger=csv; hparams.yaml beside)
    tensorboard/, wandb/      with logger=tensorboard / wandb / many
    metrics.json              the test metrics of the best checkpoint, its path, steps, epochs
    scale_figure.png          one test object decoded at several scales (paper Fig. 4)

Resuming a killed (or finished) run: run the same command again with the old run folder::

    scenegrasp train shapegrasp experiment=stage1_cpu \\
        hydra.run.dir=outputs/train_shapegrasp/runs/2024-05-01_12-00-00_123456

``ckpt_path: last`` (the default) resumes from ``<run dir>/checkpoints/last.ckpt`` when it exists
and starts afresh otherwise; ``ckpt_path=null`` always starts afresh (into a new run folder,
please: the old checkpoints would be mixed in); ``ckpt_path=<file>`` resumes from that file.
A sweep job resumes the same way in its sweep folder (``hydra.sweep.dir=<sweep folder>``),
and so does a SLURM job that submitit requeued after a preemption or time-out
(``hydra/launcher=slurm``: the same job number, so the same folder; see
``conf/hydra/launcher/slurm.yaml``). Give the same overrides as the first time (a larger
``trainer.max_epochs`` trains on): a checkpoint whose model config differs from the config's
is refused with the differing fields named, other differences from the checkpointed run's
config are logged as warnings. The CSV logger keeps the rows logged before the checkpoint and
drops those after it, TensorBoard purges its events after it and W&B continues the same run
(its id is derived from the run folder), so the logs read as one uninterrupted run.

Sweeps: ``optimized_metric=<key>`` (e.g. ``val/chamfer``, ``test/gs_ap``) names the number a
sweeper optimises. The task's result (:class:`RunSummary`, a dict) then converts to that number
with ``float()``, which is what Hydra's Optuna sweeper does with a job's return value: the best
score when the key is the checkpoint callback's ``monitor``, else the test metric, else its last
logged value. ``metrics.json`` records it under ``optimized_metric``.

Trackers: the loggers get the resolved config as hyper-parameters before fitting and, after
the test, the config file, the scale figure and the test table
(:func:`~scenegrasp.training.tracking.log_run_outputs`). W&B is finished with exit code 1 when
the task raises, so a crashed job is recorded as failed and does not leak its run into the next
job of a sweep.
"""

from __future__ import annotations

import logging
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
    config_differences,
    fit_and_test,
    optimized_metric,
    raise_config_error,
    resolve_ckpt_path,
)
from scenegrasp.training.tracking import finish_wandb, log_run_outputs
from scenegrasp.utils.io import resolved_container, write_json_atomic, write_resolved_config

# The engine's names stay importable from here (stage 1's task was their first home).
__all__ = [
    "RunSummary",
    "build_callbacks",
    "build_loggers",
    "build_shapegrasp",
    "check_optimized_metric",
    "check_resume",
    "config_differences",
    "fit_and_test",
    "optimized_metric",
    "raise_config_error",
    "resolve_ckpt_path",
    "train_shapegrasp",
]

log = logging.getLogger(__name__)


def build_shapegrasp(cfg: DictConfig) -> tuple[Any, Any]:
    """The datamodule (``data``) and the :class:`ShapeGraspModule` (``model`` + ``loss``) of
    ``cfg``; the module carries the resolved config (``run_config``) into its checkpoints."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        datamodule = instantiate(cfg.data)
    except InstantiationException as exc:  # e.g. data.batch_size=0
        raise_config_error("data", exc)
        raise
    try:
        module = instantiate(
            cfg.model, loss_config=OmegaConf.to_container(cfg.loss, resolve=True), _recursive_=False
        )
    except InstantiationException as exc:
        raise_config_error("model or loss", exc)
        raise
    module.run_config = resolved_container(cfg)
    return datamodule, module


def train_shapegrasp(cfg: DictConfig) -> RunSummary:
    """Fit the shape-grasp auto-encoder from ``cfg`` and test its best checkpoint.

    Returns:
        what ``metrics.json`` holds: ``test`` (``{"test/chamfer": ..., ...}``, ``None`` for a
        metric that is not finite), ``best_checkpoint`` / ``last_checkpoint`` (relative to the
        run folder), ``best_score`` (of ``monitor``), ``global_step``, ``epochs``, ``run_dir``,
        ``optimized_metric`` (``None`` unless ``cfg.optimized_metric`` is set; then ``float()``
        of the result is its value).
    """
    import lightning.pytorch as pl
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    run_dir = Path(str(cfg.paths.output_dir)).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, run_dir / "config.yaml")
    run_config = resolved_container(cfg)

    root = cfg.data.get("root")
    if root is not None and not Path(str(root)).is_dir():
        raise ConfigError(
            f"object set not found: data.root={root}; make it with `scenegrasp generate objects "
            "objects=<preset>` or point data.root at one"
        )
    pl.seed_everything(int(cfg.seed), workers=True)

    datamodule, module = build_shapegrasp(cfg)

    ckpt_path = resolve_ckpt_path(cfg.get("ckpt_path"), _checkpoint_dir(cfg, run_dir))
    resume_step = check_resume(ckpt_path, module, run_config) if ckpt_path else None

    loggers = build_loggers(cfg.get("logger"), run_dir, resume_step)
    callbacks = build_callbacks(cfg.get("callbacks"))
    try:
        trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    except InstantiationException as exc:  # e.g. trainer.max_epochs=-5
        raise_config_error("trainer", exc)
        raise
    exit_code = 1
    try:
        summary = fit_and_test(cfg, trainer, module, datamodule, run_config, run_dir, ckpt_path,
                               bool(cfg.get("test", True)))  # fmt: skip
        test = summary["test"]
        best = summary["best_checkpoint"] and str(run_dir / summary["best_checkpoint"])
        if trainer.is_global_zero:
            write_json_atomic(run_dir / "metrics.json", summary)
            fig_cfg = cfg.get("scale_figure") or {}
            figures: list[Path] = []
            if fig_cfg.get("enabled", False):
                if best and Path(best).is_file():  # what trainer.test used (not so in ddp_spawn)
                    from scenegrasp.models.shape_grasp_module import load_shapegrasp_weights

                    load_shapegrasp_weights(module.model, best)
                figures.append(run_dir / "scale_figure.png")
                _scale_figure(module, datamodule, figures[-1], fig_cfg, bool(test))
            log_run_outputs(trainer.loggers, run_dir, summary, figures)
        check_optimized_metric(summary)
        exit_code = 0
    finally:
        finish_wandb(loggers, exit_code)
    log.info("test metrics: %s", {k: v for k, v in test.items() if "/" not in k[5:]})
    return summary


def _scale_figure(module: Any, datamodule: Any, path: Path, fig_cfg: Any, tested: bool) -> None:
    """Paper Fig. 4 for the first test (or val) object: decoded at scales over its category's range."""
    import numpy as np

    from scenegrasp.objects.categories import ID_TO_CATEGORY
    from scenegrasp.vis.scale_figure import write_scale_figure

    try:
        loader = datamodule.test_dataloader() if tested else datamodule.val_dataloader()
        batch = next(iter(loader))
        category = ID_TO_CATEGORY.get(int(batch["category"][0]))
        lo, hi = category.scale_range if category is not None else (0.1, 0.4)
        scales = list(fig_cfg.get("scales") or np.linspace(lo, hi, int(fig_cfg.get("n_scales", 4))))
        name = batch["instance_id"][0] if "instance_id" in batch else "object"
        write_scale_figure(
            module.model,
            batch["points"][0],
            scales,
            path,
            n_grasps=int(fig_cfg.get("n_grasps", 5)),
            title=f"{name}: decoded at {len(scales)} scales",
            category=int(batch["category"][0]),
        )
        log.info("wrote %s", path)
    except Exception as exc:  # a figure must not fail a finished training run
        log.warning("scale figure not written: %s: %s", type(exc).__name__, exc)
