"""What a training run sends to its experiment trackers besides the per-step metrics: its config,
figures and final table, and the W&B run's end (docs/configs_and_sweeps.md#what-a-run-sends-to-its-trackers)."""

from __future__ import annotations

import logging
import os
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from scenegrasp.training.wandb_files import read_wandb_history, wandb_records
from scenegrasp.utils.io import stable_hash
from scenegrasp.utils.markdown import markdown_table

__all__ = [
    "finish_wandb",
    "log_run_outputs",
    "metrics_table",
    "read_wandb_history",
    "wandb_offline",
    "wandb_overrides",
    "wandb_records",
    "wandb_run_id",
]

log = logging.getLogger(__name__)


def _kind_of_class(name: str) -> str:
    """``"wandb"``, ``"tensorboard"`` or ``"other"`` from a logger class (or target) name."""
    if "Wandb" in name:
        return "wandb"
    if "TensorBoard" in name:
        return "tensorboard"
    return "other"


def _kind(logger: Any) -> str:
    return _kind_of_class(type(logger).__name__)


def wandb_run_id(run_dir: Path) -> str:
    """The W&B run id of a run folder: ``sg-`` and a hash of its resolved path.

    A resumed training run and an evaluation logged to the run (``track_run``) find the same
    id, so they continue the same W&B run.
    """
    return f"sg-{stable_hash(str(Path(run_dir).resolve()), 12)}"


def wandb_offline(value: Any) -> bool:
    """``logger.wandb.offline``: ``null`` follows ``$WANDB_MODE`` (offline when unset)."""
    if value is not None:
        return bool(value)
    return os.environ.get("WANDB_MODE", "offline").strip().lower() in ("offline", "dryrun")


def wandb_overrides(lg_cfg: Mapping[str, Any], run_dir: Path) -> dict[str, Any]:
    """What is added to a ``logger.wandb`` node when it is instantiated for ``run_dir``.

    ``offline`` (:func:`wandb_offline`) and, unless the node sets ``id`` or ``version``, the
    run id of the folder (:func:`wandb_run_id`).
    """
    extra: dict[str, Any] = {"offline": wandb_offline(lg_cfg.get("offline"))}
    if not lg_cfg.get("id") and not lg_cfg.get("version"):
        extra["id"] = wandb_run_id(run_dir)
    return extra


def metrics_table(
    metrics: Mapping[str, Any], prefix: str = "test/"
) -> tuple[list[str], list[list[Any]]]:
    """``{"test/chamfer": .., "test/chamfer/mug": ..}`` -> (columns, rows): one row per category.

    Columns: ``category`` then each metric (``chamfer``, ``gs_ap``, ...); the first row,
    ``all``, holds the overall values, the others the ``<metric>/<category>`` ones (``None``
    where a category lacks a metric).
    """
    overall: dict[str, Any] = {}
    per_category: dict[str, dict[str, Any]] = {}
    for key, value in metrics.items():
        if not key.startswith(prefix):
            continue
        parts = key[len(prefix) :].split("/")
        if len(parts) == 1:
            overall[parts[0]] = value
        elif len(parts) == 2:
            per_category.setdefault(parts[1], {})[parts[0]] = value
    names = sorted(overall) + sorted({m for c in per_category.values() for m in c} - set(overall))
    rows = [["all", *[overall.get(m) for m in names]]]
    rows += [[cat, *[vals.get(m) for m in names]] for cat, vals in sorted(per_category.items())]
    return ["category", *names], rows


def _png_hwc(path: Path) -> Any:
    """(H, W, 3) uint8 RGB of a PNG (matplotlib reads it as floats in [0, 1], maybe RGBA)."""
    import matplotlib.image
    import numpy as np

    image = np.asarray(matplotlib.image.imread(str(path)))
    if image.dtype != np.uint8:
        image = (np.clip(image, 0.0, 1.0) * 255).round().astype(np.uint8)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=-1)
    return image[..., :3]


def log_run_outputs(
    loggers: Sequence[Any],
    run_dir: Path,
    summary: Mapping[str, Any],
    figures: Sequence[Path] = (),
) -> None:
    """Log ``config.yaml``, ``figures`` and the test table of ``summary`` to W&B / TensorBoard.

    Call on rank 0 after the run (``summary`` is the task's ``metrics.json`` content). A tracker
    that fails is logged as a warning: tracking must not fail a finished run.
    """
    step = int(summary.get("global_step") or 0)
    test = summary.get("test") or {}
    columns, rows = metrics_table(test)
    config = run_dir / "config.yaml"
    pictures = [p for p in figures if p.is_file()]
    for logger in loggers:
        kind = _kind(logger)
        try:
            if kind == "wandb":
                _log_wandb(logger, config, pictures, columns, rows, summary, step)
            elif kind == "tensorboard":
                _log_tensorboard(logger, config, pictures, columns, rows, step)
        except Exception as exc:
            log.warning("%s: run outputs not logged: %s: %s", kind, type(exc).__name__, exc)


def _log_wandb(
    logger: Any,
    config: Path,
    pictures: Sequence[Path],
    columns: list[str],
    rows: list[list[Any]],
    summary: Mapping[str, Any],
    step: int,
) -> None:
    run = logger.experiment
    if config.is_file():  # not "config.yaml": W&B's own name for the run config file
        copy = Path(run.dir) / "resolved_config.yaml"
        shutil.copyfile(config, copy)
        run.save(str(copy), base_path=str(run.dir), policy="now")
    for path in pictures:
        logger.log_image(key=f"figures/{path.stem}", images=[str(path)])
    if len(columns) > 1:
        logger.log_table(key="tables/test", columns=columns, data=rows)
    keys = ("global_step", "epochs", "best_score", "monitor", "best_checkpoint")
    run.summary.update({f"run/{k}": summary.get(k) for k in keys})
    optimized = summary.get("optimized_metric")
    if isinstance(optimized, Mapping):
        run.summary.update({"run/optimized_metric": optimized.get("name"),
                            "run/optimized_value": optimized.get("value")})  # fmt: skip
    log.debug(
        "wandb: logged config, %d figure(s) and the test table at step %d", len(pictures), step
    )


def _log_tensorboard(
    logger: Any,
    config: Path,
    pictures: Sequence[Path],
    columns: list[str],
    rows: list[list[Any]],
    step: int,
) -> None:
    writer = logger.experiment
    if config.is_file():
        text = config.read_text(encoding="utf-8")
        writer.add_text("config", "```yaml\n" + text + "\n```", step)
    for path in pictures:
        writer.add_image(f"figures/{path.stem}", _png_hwc(path), step, dataformats="HWC")
    if len(columns) > 1:
        writer.add_text("tables/test", markdown_table(columns, rows), step)
    writer.flush()


def finish_wandb(loggers: Sequence[Any], exit_code: int = 0) -> None:
    """``wandb.finish(exit_code)`` when a W&B logger started a run (1: the run failed)."""
    if not any(_kind(lg) == "wandb" for lg in loggers):
        return
    import wandb

    run = wandb.run
    if run is None:
        return
    log_file = Path(run.settings.sync_file) if run.settings._offline else None
    wandb.finish(exit_code=exit_code)
    if log_file is not None:
        _wait_for_exit_record(log_file)


def _wait_for_exit_record(log_file: Path, timeout_s: float = 60.0) -> None:
    """Block until wandb-core has written the run's exit record to its ``.wandb`` file.

    ``wandb.finish`` returns once the exit is acknowledged, but wandb-core closes (flushes) the
    transaction log asynchronously, so on a loaded machine a reader right after ``finish`` (a
    test, an eval continuing the run) could see the log without its tail.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if any(r.WhichOneof("record_type") == "exit" for r in wandb_records(log_file)):
                return
        except (OSError, ValueError):
            pass  # not created or not yet headed: wait
        if time.monotonic() > deadline:
            log.warning("W&B: %s has no exit record %.0f s after finish", log_file, timeout_s)
            return
        time.sleep(0.05)
