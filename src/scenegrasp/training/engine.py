"""The training engine both stages share: resume checks, loggers and callbacks, fit then test, the run summary."""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from scenegrasp.config import ConfigError
from scenegrasp.training.tracking import wandb_overrides

log = logging.getLogger(__name__)


METRICS_FORMAT_VERSION = 1

#: Config keys whose change between a run and its resumption is expected (not warned about).
_RESUME_FREE_KEYS = ("paths", "ckpt_path", "trainer.max_epochs", "trainer.max_steps", "logger",
                     "callbacks.progress_bar", "scale_figure", "test", "data.num_workers")  # fmt: skip


def _checkpoint_dir(cfg: DictConfig, run_dir: Path) -> Path:
    """The ModelCheckpoint callback's ``dirpath`` (default ``<run dir>/checkpoints``)."""
    for node in (cfg.get("callbacks") or {}).values():
        if isinstance(node, Mapping) and str(node.get("_target_", "")).endswith("ModelCheckpoint"):
            if node.get("dirpath"):
                return Path(str(node["dirpath"]))
    return run_dir / "checkpoints"


def resolve_ckpt_path(value: Any, checkpoint_dir: Path) -> Path | None:
    """``ckpt_path`` -> the checkpoint to resume from, or ``None`` (start afresh).

    ``null``: none; ``"last"``: ``checkpoint_dir/last.ckpt`` if it exists, else none; anything
    else: that file, which must exist (``ConfigError`` otherwise).
    """
    if value is None or str(value).strip().lower() in ("", "null", "none"):
        return None
    if str(value) == "last":
        last = checkpoint_dir / "last.ckpt"
        if last.is_file():
            return last
        log.info("no %s: starting a new run", last)
        return None
    path = Path(str(value)).expanduser()
    if not path.is_file():
        raise ConfigError(f"ckpt_path={value!r}: no such checkpoint file")
    return path


def _resume_step(ckpt: Mapping[str, Any]) -> int:
    """The logging step a run resumed from ``ckpt`` logs its first training batch at.

    That is the checkpoint's ``global_step`` (optimizer steps done; rows logged by the
    validation that wrote the checkpoint carry ``global_step - 1``). The loop's own
    ``_batches_that_stepped`` is not used: in a checkpoint written during validation it still
    lags one behind.
    """
    return int(ckpt.get("global_step", 0))


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, Mapping):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: node}


def config_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``"key: old -> new"`` for every leaf that differs, except :data:`_RESUME_FREE_KEYS`."""
    a, b = _flatten(old), _flatten(new)

    def free(key: str) -> bool:
        return any(key == f or key.startswith(f + ".") for f in _RESUME_FREE_KEYS)

    return [
        f"{k}: {a.get(k, '<unset>')!r} -> {b.get(k, '<unset>')!r}"
        for k in sorted(set(a) | set(b))
        if not free(k) and a.get(k, "<unset>") != b.get(k, "<unset>")
    ]


def check_resume(
    ckpt_path: Path,
    module: Any,
    run_config: Mapping[str, Any],
    check_model: Callable[[Mapping[str, Any], Any, str], None] | None = None,
) -> int:
    """Check that ``ckpt_path`` can be resumed with this config; return its logging step.

    Args:
        check_model: ``(checkpoint, expected model config, source)`` raising ``ValueError``
            when the checkpoint holds another model; default: the stage-1 auto-encoder check.

    Raises:
        ConfigError: the checkpoint's model config differs from ``module.model_config``.
    """
    from scenegrasp.models.shape_grasp_module import (
        CHECKPOINT_KEY,
        check_checkpoint_model_config,
        read_checkpoint,
    )

    check = check_model if check_model is not None else check_checkpoint_model_config
    try:
        ckpt = read_checkpoint(ckpt_path)
        check(ckpt, module.model_config, str(ckpt_path))
    except ValueError as exc:
        raise ConfigError(f"cannot resume: {exc}") from exc
    old = (ckpt.get(CHECKPOINT_KEY) or {}).get("run_config")
    if isinstance(old, Mapping):
        diff = config_differences(old, run_config)
        if diff:
            log.warning(
                "resuming %s with a config that differs from that run's in %d place(s): %s",
                ckpt_path, len(diff), "; ".join(diff[:10]) + (" ..." if len(diff) > 10 else ""),
            )  # fmt: skip
    step = _resume_step(ckpt)
    log.info("resuming from %s (epoch %s, step %d)", ckpt_path, ckpt.get("epoch"), step)
    return step


def build_loggers(node: Any, run_dir: Path, resume_step: int | None) -> list[Any]:
    """Instantiate every ``logger.<name>`` that has a ``_target_`` (a null entry is skipped)."""
    from hydra.utils import instantiate

    loggers = []
    for name, lg_cfg in (node or {}).items():
        if not isinstance(lg_cfg, Mapping) or "_target_" not in lg_cfg:
            continue
        target = str(lg_cfg["_target_"])
        extra: dict[str, Any] = {}
        if target.endswith("WandbLogger"):  # offline, and the run folder's id: resumes continue it
            extra.update(wandb_overrides(lg_cfg, run_dir))
        elif target.endswith("TensorBoardLogger") and resume_step is not None:
            extra["purge_step"] = resume_step
        logger = instantiate(lg_cfg, **extra)
        if hasattr(logger, "resume_step"):
            logger.resume_step = resume_step
        log.debug("logger %s: %s", name, type(logger).__name__)
        loggers.append(logger)
    return loggers


def build_callbacks(node: Any) -> list[Any]:
    """Instantiate every ``callbacks.<name>`` that has a ``_target_``."""
    from hydra.utils import instantiate

    return [
        instantiate(c) for c in (node or {}).values() if isinstance(c, Mapping) and "_target_" in c
    ]


def _json_value(value: Any) -> Any:
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _relative(path: str | os.PathLike[str] | None, run_dir: Path) -> str | None:
    if not path:
        return None
    p = Path(path).resolve()
    try:
        return str(p.relative_to(run_dir.resolve()))
    except ValueError:
        return str(p)


class RunSummary(dict[str, Any]):
    """A train task's result, ``metrics.json``'s content; ``float()`` of it is the optimised metric.

    Hydra's Optuna sweeper takes ``float(return value)`` of every job: with ``optimized_metric``
    set, that is ``self["optimized_metric"]["value"]`` (NaN when the value was not finite).
    ``logged_keys`` (not an item: not in ``metrics.json``) lists the metric keys the run logged.
    """

    logged_keys: tuple[str, ...] = ()

    def __float__(self) -> float:
        opt = self.get("optimized_metric")
        if not isinstance(opt, Mapping):
            raise TypeError(
                "this run has no optimized metric: set optimized_metric=<a logged key, e.g. "
                "val/chamfer> for a sweeper that optimises the task's result"
            )
        value = opt.get("value")
        return float("nan") if value is None else float(value)


def optimized_metric(
    name: str, test: Mapping[str, Any], fit_metrics: Mapping[str, Any],
    monitor: str | None, best_score: Any,
) -> dict[str, Any]:  # fmt: skip
    """``{"name", "value", "source"}`` of the metric ``name`` a sweeper optimises.

    ``source``: ``"best"`` (``name`` is the checkpoint monitor: its best score, the score of the
    checkpoint that was tested), ``"test"`` (a test metric of that checkpoint), ``"last"`` (its
    last value logged during fitting, e.g. ``train/loss``) or ``None`` (never logged).
    """
    if monitor and name == monitor and best_score is not None:
        return {"name": name, "value": _json_value(best_score), "source": "best"}
    if name in test:
        return {"name": name, "value": _json_value(test[name]), "source": "test"}
    if name in fit_metrics:
        return {"name": name, "value": _json_value(fit_metrics[name]), "source": "last"}
    return {"name": name, "value": None, "source": None}


def check_optimized_metric(summary: RunSummary) -> None:
    """Raise :class:`ConfigError` when the run's ``optimized_metric`` was never logged."""
    opt = summary.get("optimized_metric")
    if isinstance(opt, Mapping) and opt.get("source") is None:
        keys = sorted(summary.logged_keys)
        raise ConfigError(
            f"optimized_metric={opt['name']!r} was not logged by this run; logged keys: "
            f"{', '.join(keys[:40])}{' ...' if len(keys) > 40 else ''}"
        )


def raise_config_error(keys: str, exc: Exception) -> None:
    """Raise a constructor's ``ValueError``/``TypeError`` (a config value it refuses, a key it
    does not take) or Lightning's ``MisconfigurationException`` as a one-line
    :class:`ConfigError` naming the config; return otherwise."""
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    cause = exc.__cause__
    if isinstance(cause, ConfigError):
        raise cause from None
    if isinstance(cause, ValueError | TypeError | MisconfigurationException):
        raise ConfigError(f"the {keys} config: {' '.join(str(cause).split())}") from exc


@contextmanager
def interrupt_ends_the_run(trainer: Any, checkpoint_dir: Path) -> Iterator[None]:
    """Ctrl-C inside ``trainer.fit`` / ``trainer.test`` raises ``KeyboardInterrupt`` (exit 130).

    Lightning catches the ``KeyboardInterrupt`` itself: it runs the callbacks' ``on_exception``,
    finalises the loggers as failed, tears down, sets ``SIGINT`` to be ignored and calls
    ``sys.exit(1)``; checkpoints already written (``last.ckpt`` of the last validation) are left
    as they are and nothing new is saved. That ``SystemExit`` (raised while handling the
    interrupt) becomes a ``KeyboardInterrupt`` again, so that the CLI exits 130 as for Ctrl-C
    anywhere else; the ``SIGINT`` handler is put back first. Any other ``SystemExit`` passes.
    """
    handler = signal.getsignal(signal.SIGINT)
    try:
        yield
    except SystemExit as exc:
        if not isinstance(exc.__context__, KeyboardInterrupt):
            raise
        if handler is not None:
            with contextlib.suppress(ValueError):  # only the main thread may set handlers
                signal.signal(signal.SIGINT, handler)
        last = checkpoint_dir / "last.ckpt"
        log.warning(
            "interrupted (Ctrl-C) at global step %d: %s", int(trainer.global_step),
            f"{last} (the last validation) is kept: run the same command to resume"
            if last.is_file() else "no checkpoint was written yet",
        )  # fmt: skip
        raise KeyboardInterrupt from None


def fit_and_test(cfg: DictConfig, trainer: Any, module: Any, datamodule: Any,
                 run_config: Mapping[str, Any], run_dir: Path, ckpt_path: Path | None,
                 test_enabled: bool) -> RunSummary:  # fmt: skip
    """Fit (resuming from ``ckpt_path``), test the best checkpoint, and the run summary.

    The summary (``metrics.json``'s content, written by the caller) holds the test metrics, the
    best and last checkpoints relative to ``run_dir``, the monitored key and best score, the
    global step, the epochs done, what the run resumed from and the optimised metric
    (``cfg.optimized_metric``, see :func:`optimized_metric`).
    """
    for logger in trainer.loggers:
        logger.log_hyperparams(run_config)
    with warnings.catch_warnings():
        if ckpt_path is not None:  # resuming into its own run folder: expected
            warnings.filterwarnings("ignore", message=r"Checkpoint directory .* not empty")
        with interrupt_ends_the_run(trainer, _checkpoint_dir(cfg, run_dir)):
            trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)

    fit_metrics = {k: _json_value(v) for k, v in trainer.callback_metrics.items()}
    fit = _fit_state(trainer, _checkpoint_dir(cfg, run_dir) / "last.ckpt")
    best = fit["best"]
    test: dict[str, Any] = {}
    if test_enabled:
        if not best:
            log.warning("no best checkpoint (checkpointing off?): testing the final weights")
        with interrupt_ends_the_run(trainer, _checkpoint_dir(cfg, run_dir)):
            results = trainer.test(module, datamodule=datamodule, ckpt_path=best or None)
        test = {k: _json_value(v) for k, v in (results[0] if results else {}).items()}
    monitor = getattr(trainer.checkpoint_callback, "monitor", None)
    name = cfg.get("optimized_metric")
    summary = RunSummary(
        format_version=METRICS_FORMAT_VERSION,
        run_dir=str(run_dir),
        test=test,
        best_checkpoint=_relative(best, run_dir),
        last_checkpoint=_relative(fit["last"], run_dir),
        monitor=monitor,
        best_score=_json_value(fit["best_score"]),
        global_step=fit["global_step"],
        epochs=fit["epochs"],
        resumed_from=_relative(ckpt_path, run_dir),
        optimized_metric=(
            optimized_metric(str(name), test, fit_metrics, monitor, fit["best_score"])
            if name
            else None
        ),
    )
    summary.logged_keys = tuple(sorted(set(fit_metrics) | set(test)))
    return summary


def _fit_state(trainer: Any, last_ckpt: Path) -> dict[str, Any]:
    """Global step, epochs done, best and last checkpoint paths and the best score after fit.

    A spawned strategy (``ddp_spawn``) fits in child processes: this process's loops stay at 0
    and its checkpoint callback learns only the best path. The rest then comes from
    ``last_ckpt`` (memory-mapped: the weights are not read).
    """
    cb = trainer.checkpoint_callback
    state = {
        "global_step": int(trainer.global_step),
        "epochs": int(trainer.current_epoch),
        "best": getattr(cb, "best_model_path", "") or "",
        "last": getattr(cb, "last_model_path", "") or "",
        "best_score": getattr(cb, "best_model_score", None),
    }
    if state["global_step"] == 0 and last_ckpt.is_file():
        from scenegrasp.utils.checkpoint_io import read_checkpoint

        ckpt = read_checkpoint(last_ckpt, what="last checkpoint", mmap=True)
        batches = ckpt.get("loops", {}).get("fit_loop", {}).get("epoch_loop.batch_progress", {})
        state["global_step"] = int(ckpt.get("global_step", 0))
        state["epochs"] = int(ckpt.get("epoch", 0)) + int(bool(batches.get("is_last_batch")))
        state["last"] = str(last_ckpt)
        for key, value in (ckpt.get("callbacks") or {}).items():
            if str(key).startswith("ModelCheckpoint") and isinstance(value, Mapping):
                state["best"] = state["best"] or value.get("best_model_path") or ""
                if state["best_score"] is None:
                    state["best_score"] = value.get("best_model_score")
    return state
