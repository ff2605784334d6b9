"""A finished training run's folder: its saved config (with overrides) and its checkpoints."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import ConfigError
from scenegrasp.utils.io import read_json
from scenegrasp.utils.safe_config import load_saved_config

__all__ = ["TRAINING_TASKS", "find_checkpoint", "load_run_config"]

TRAINING_TASKS = ("train_shapegrasp", "train_scenegrasp")
#: Trainer settings for the re-test, applied before the user's overrides.
_ONE_DEVICE = ("trainer.devices=1", "trainer.num_nodes=1", "trainer.strategy=auto")


def load_run_config(run_dir: Path, overrides: Sequence[str] = ()) -> DictConfig:
    """The saved ``config.yaml`` of a training run with dot-list ``overrides`` merged in.

    The file is read with :func:`~scenegrasp.utils.safe_config.load_saved_config`: resolved,
    and refused when it names a ``_target_`` or a resolver that is not allowed (a run folder
    from elsewhere must not run code).

    Raises:
        ConfigError: no ``config.yaml``, a target or resolver that is not allowed, a config of
            another task, or a bad override.
    """
    path = run_dir / "config.yaml"
    if not path.is_file():
        raise ConfigError(f"run_dir={run_dir}: no config.yaml (not a training run folder?)")
    saved = load_saved_config(path)
    if not isinstance(saved, DictConfig) or saved.get("task_name") not in TRAINING_TASKS:
        task = saved.get("task_name") if isinstance(saved, DictConfig) else None
        raise ConfigError(
            f"{path}: task_name={task!r}, not one of the training tasks {TRAINING_TASKS}"
        )
    try:
        extra = OmegaConf.from_dotlist([*_ONE_DEVICE, *overrides])
    except Exception as exc:
        raise ConfigError(f"overrides={list(overrides)}: {exc}") from exc
    return OmegaConf.merge(saved, extra)  # type: ignore[return-value]


def find_checkpoint(run_dir: Path, which: str) -> Path:
    """``best`` (``metrics.json``'s ``best_checkpoint``), ``last`` or a path (relative to the run).

    Raises:
        ConfigError: the checkpoint is not there.
    """
    if which == "last":
        path = run_dir / "checkpoints" / "last.ckpt"
    elif which == "best":
        metrics = run_dir / "metrics.json"
        best = read_json(metrics).get("best_checkpoint") if metrics.is_file() else None
        if not best:
            raise ConfigError(
                f"{run_dir}: metrics.json names no best checkpoint (an unfinished run?); "
                "give checkpoint=last or checkpoint=<file>"
            )
        path = run_dir / best
    else:
        path = Path(which).expanduser()
        if not path.is_absolute() and not path.is_file():
            path = run_dir / path
    if not path.is_file():
        raise ConfigError(f"checkpoint={which!r}: no such file {path}")
    return path
