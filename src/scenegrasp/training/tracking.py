"""What a training run sends to its experiment trackers besides the per-step metrics.

Lightning's loggers get the per-step ``train/*``, ``val/*`` and ``test/*`` metrics and (from the
train task) the resolved config as hyper-parameters. :func:`log_run_outputs` adds, once the run
is done, on rank 0:

* the resolved ``config.yaml`` (W&B: the run file ``resolved_config.yaml``; TensorBoard: a
  text entry ``config``);
* pictures (the stage-1 scale figure): W&B ``figures/<name>`` images, TensorBoard images;
* the final table (test metrics per category, ``tables/test``): a W&B table and a Markdown
  text entry in TensorBoard; the run summary (steps, best score, optimised metric) in the W&B
  summary.

The CSV logger needs none of this: ``config.yaml``, ``metrics.json`` and the figure are files of
the run folder already.

:func:`finish_wandb` closes the W&B run with the exit code of the task (1 when it raised), so
that a crashed job is recorded as failed and the next job of an in-process sweep starts a run
of its own. :func:`read_wandb_history` reads the history rows of an offline run's ``.wandb``
file without wandb (a LevelDB-style log of protobuf records), for tests and scripts.
"""

from __future__ import annotations

import json
import logging
import shutil
import struct
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from scenegrasp.utils.markdown import markdown_table

log = logging.getLogger(__name__)

__all__ = [
    "finish_wandb",
    "log_run_outputs",
    "metrics_table",
    "read_wandb_history",
    "wandb_records",
]


def _kind(logger: Any) -> str:
    name = type(logger).__name__
    if "Wandb" in name:
        return "wandb"
    if "TensorBoard" in name:
        return "tensorboard"
    return "other"


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Logging the run's outputs
# --------------------------------------------------------------------------------------------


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

    if wandb.run is not None:
        wandb.finish(exit_code=exit_code)


# --------------------------------------------------------------------------------------------
# Reading an offline run
# --------------------------------------------------------------------------------------------

_BLOCK = 32768
_HEADER = 7  # both the file header (":W&B", magic, version) and each record's (crc, len, type)
_FULL, _FIRST, _MIDDLE, _LAST = 1, 2, 3, 4


def wandb_records(path: str | Path) -> Iterator[Any]:
    """The protobuf ``Record`` messages of a ``.wandb`` file, in order.

    The file is a LevelDB-style log: a 7-byte header (``:W&B``, magic, version), then 32 KiB
    blocks of chunks, each with a 7-byte header (CRC32C, length, type FULL/FIRST/MIDDLE/LAST);
    a record is one FULL chunk or FIRST, MIDDLE..., LAST. CRCs are not checked.

    Raises:
        ValueError: not a ``.wandb`` file.
    """
    from wandb.proto import wandb_internal_pb2

    data = Path(path).read_bytes()
    if data[:4] != b":W&B":
        raise ValueError(f"{path} is not a W&B transaction log (no ':W&B' header)")
    pos, pending = _HEADER, b""
    while pos + _HEADER <= len(data):
        left = _BLOCK - pos % _BLOCK
        if left < _HEADER:  # the block's tail is padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + _HEADER])
        if length == 0 and kind == 0:
            pos += left
            continue
        chunk = data[pos + _HEADER : pos + _HEADER + length]
        pos += _HEADER + length
        if kind == _FIRST:
            pending = chunk
            continue
        if kind == _MIDDLE:
            pending += chunk
            continue
        payload = chunk if kind == _FULL else pending + chunk
        pending = b""
        record = wandb_internal_pb2.Record()  # type: ignore[attr-defined]
        record.ParseFromString(payload)
        yield record


def read_wandb_history(run_path: str | Path) -> dict[str, Any]:
    """History rows, config keys and exit code of an offline run (its folder or ``.wandb`` file).

    Returns:
        ``{"history": [{key: value, ...}, ...], "config_keys": [...], "files": [...],
        "exit_code": int | None}``; values are decoded from JSON, nested keys joined by ``/``.
    """
    path = Path(run_path)
    if path.is_dir():
        found = sorted(path.glob("*.wandb"))
        if not found:
            raise FileNotFoundError(f"no .wandb file in {path}")
        path = found[0]
    history: list[dict[str, Any]] = []
    config_keys: list[str] = []
    files: list[str] = []
    exit_code: int | None = None
    for record in wandb_records(path):
        kind = record.WhichOneof("record_type")
        if kind == "history":
            history.append(
                {(i.key or "/".join(i.nested_key)): json.loads(i.value_json)
                 for i in record.history.item}
            )  # fmt: skip
        elif kind == "config":
            config_keys += [i.key or "/".join(i.nested_key) for i in record.config.update]
        elif kind == "files":
            files += [f.path for f in record.files.files]
        elif kind == "exit":
            exit_code = int(record.exit.exit_code)
    return {"history": history, "config_keys": config_keys, "files": files, "exit_code": exit_code}
