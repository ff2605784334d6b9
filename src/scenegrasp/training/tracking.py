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

:func:`log_eval_to_run` sends an evaluation (``scenegrasp eval ... track_run=<run folder>``) to
the trackers of the training run it evaluates, built from that run's saved ``config.yaml``
(its ``logger`` node):

* W&B continues the same run (:func:`wandb_run_id`, ``resume="allow"``; offline as
  :func:`wandb_offline` says): the tables as W&B tables ``<prefix>/<table>`` (``**`` bold
  stripped), the plots as images ``<prefix>/<plot stem>``, the numeric metrics as summary
  entries ``<prefix>/<key>`` (nested keys joined by ``/``);
* TensorBoard writes into the run's log folder (its latest ``version_*`` when the logger's
  ``version`` is null): the tables as Markdown text entries, the plots as images, the metrics
  as scalars, at the run's last global step;
* CSV gets nothing (the eval folder holds the tables as CSV and Markdown already).

:func:`build_loggers <scenegrasp.training.train.build_loggers>` and :func:`log_eval_to_run`
share :func:`wandb_overrides`, so the W&B run id is derived from the run folder in one place.

:func:`finish_wandb` closes the W&B run with the exit code of the task (1 when it raised), so
that a crashed job is recorded as failed and the next job of an in-process sweep starts a run
of its own. :func:`read_wandb_history` reads the history rows, summary and run id of an offline
run's ``.wandb`` file without wandb (a LevelDB-style log of protobuf records), for tests and
scripts.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import os
import shutil
import struct
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenegrasp.config import ConfigError
from scenegrasp.utils.io import read_json, stable_hash
from scenegrasp.utils.markdown import markdown_table

log = logging.getLogger(__name__)

__all__ = [
    "finish_wandb",
    "flat_scalars",
    "log_eval_to_run",
    "log_run_outputs",
    "metrics_table",
    "read_wandb_history",
    "run_logger_config",
    "wandb_offline",
    "wandb_overrides",
    "wandb_records",
    "wandb_run_id",
]


def _kind_of_class(name: str) -> str:
    """``"wandb"``, ``"tensorboard"`` or ``"other"`` from a logger class (or target) name."""
    if "Wandb" in name:
        return "wandb"
    if "TensorBoard" in name:
        return "tensorboard"
    return "other"


def _kind(logger: Any) -> str:
    return _kind_of_class(type(logger).__name__)


# --------------------------------------------------------------------------------------------
# Logger construction shared by the training run and the evaluation logged to it
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Logging an evaluation to the training run it evaluates
# --------------------------------------------------------------------------------------------


def run_logger_config(run_dir: Path) -> dict[str, dict[str, Any]]:
    """The ``logger.<name>`` nodes (those with a ``_target_``) of a run folder's ``config.yaml``.

    A ``save_dir`` inside the run's saved ``paths.output_dir`` is moved into ``run_dir``, so a
    run folder that was copied or moved elsewhere still logs into itself.

    The file is read with :func:`~scenegrasp.utils.safe_config.load_saved_config`: a
    ``_target_`` or resolver anywhere in it that is not allowed is refused before any logger
    is built.

    Raises:
        ConfigError: ``run_dir`` has no ``config.yaml`` (it is not a folder written by
            ``scenegrasp train ...``), that file is not a mapping, or it names a target or a
            resolver that is not allowed.
    """
    from omegaconf import OmegaConf

    from scenegrasp.utils.safe_config import load_saved_config

    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise ConfigError(
            f"track_run={run_dir}: no {path} (expected a training run folder, as written by "
            "`scenegrasp train ...`)"
        )
    config = OmegaConf.to_container(load_saved_config(path), resolve=True)
    if not isinstance(config, dict):
        raise ConfigError(f"{path}: not a mapping")
    old_root = (config.get("paths") or {}).get("output_dir")
    nodes: dict[str, dict[str, Any]] = {}
    for name, node in (config.get("logger") or {}).items():
        if isinstance(node, dict) and "_target_" in node:
            if old_root and node.get("save_dir"):
                node["save_dir"] = _moved(str(node["save_dir"]), str(old_root), Path(run_dir))
            nodes[str(name)] = node
    return nodes


def _moved(path: str, old_root: str, new_root: Path) -> str:
    """``path`` with its prefix ``old_root`` replaced by ``new_root`` (unchanged when outside)."""
    try:
        return str(new_root / Path(path).relative_to(old_root))
    except ValueError:
        return path


def flat_scalars(metrics: Mapping[str, Any], sep: str = "/") -> dict[str, int | float]:
    """The finite numeric leaves of nested ``metrics``, keys joined by ``sep``.

    Lists, strings, ``None``, bools and NaN / infinite values are left out; NumPy scalars become
    Python numbers.
    """
    import numpy as np

    out: dict[str, int | float] = {}

    def walk(key: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for k, v in value.items():
                walk(f"{key}{sep}{k}" if key else str(k), v)
        elif isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
            number = value.item() if isinstance(value, np.generic) else value
            if isinstance(number, (int, float)) and math.isfinite(number):
                out[key] = number

    walk("", metrics)
    return out


def _node_kind(lg_cfg: Mapping[str, Any]) -> str:
    return _kind_of_class(str(lg_cfg.get("_target_", "")).rsplit(".", 1)[-1])


def _run_step(run_dir: Path) -> int:
    """The training run's last global step (its ``metrics.json``), 0 when unknown."""
    try:
        return int(read_json(run_dir / "metrics.json").get("global_step") or 0)
    except (OSError, ValueError, TypeError, AttributeError):
        return 0


def _plain(cell: Any) -> Any:
    """A table cell without Markdown bold (``**``)."""
    return cell.replace("**", "") if isinstance(cell, str) else cell


def _tensorboard_version(lg_cfg: Mapping[str, Any]) -> Any:
    """The node's ``version``; when null, the latest ``version_N`` of its log root (None: none)."""
    version = lg_cfg.get("version")
    if version is not None:
        return version
    name = lg_cfg.get("name", "lightning_logs") or ""  # Lightning's default name
    root = Path(str(lg_cfg.get("save_dir") or ".")) / str(name)
    found = [int(p.name[8:]) for p in root.glob("version_*") if p.is_dir() and p.name[8:].isdigit()]
    return max(found) if found else None


@dataclass(frozen=True)
class _EvalRecord:
    """What an evaluation logs to a run: tables ``{name: (headers, rows)}``, existing picture
    files, flat numeric metrics, the key prefix (``eval/<split>``) and the run's last step."""

    tables: Mapping[str, tuple[list[str], list[list[Any]]]]
    pictures: Sequence[Path]
    scalars: Mapping[str, int | float]
    prefix: str
    step: int


def _log_eval_wandb(lg_cfg: Mapping[str, Any], run_dir: Path, record: _EvalRecord) -> None:
    """Continue the run's W&B run: tables and images (``trainer/global_step`` = the run's
    step), summary entries; then finish it."""
    from hydra.utils import instantiate

    logger = instantiate(dict(lg_cfg), **wandb_overrides(lg_cfg, run_dir), resume="allow")
    prefix, step = record.prefix, record.step
    try:
        for name, (headers, rows) in record.tables.items():
            logger.log_table(key=f"{prefix}/{name}", columns=[_plain(h) for h in headers],
                             data=[[_plain(c) for c in row] for row in rows], step=step)  # fmt: skip
        for path in record.pictures:
            logger.log_image(key=f"{prefix}/{path.stem}", images=[str(path)], step=step)
        logger.experiment.summary.update({f"{prefix}/{k}": v for k, v in record.scalars.items()})
    finally:
        finish_wandb([logger], exit_code=0)  # the training run did not fail


def _log_eval_tensorboard(lg_cfg: Mapping[str, Any], record: _EvalRecord) -> None:
    """Write into the run's TensorBoard folder: Markdown texts, images, scalars at its step."""
    from hydra.utils import instantiate

    logger = instantiate(dict(lg_cfg), version=_tensorboard_version(lg_cfg))
    writer = logger.experiment
    prefix, step = record.prefix, record.step
    try:
        for name, (headers, rows) in record.tables.items():
            writer.add_text(f"{prefix}/{name}", markdown_table(headers, rows), step)
        for path in record.pictures:
            writer.add_image(f"{prefix}/{path.stem}", _png_hwc(path), step, dataformats="HWC")
        for key, value in record.scalars.items():
            writer.add_scalar(f"{prefix}/{key}", value, step)
    finally:
        writer.flush()
        writer.close()


def log_eval_to_run(
    run_dir: Path,
    tables: Mapping[str, tuple[list[str], list[list[Any]]]],
    figures: Sequence[Path],
    metrics: Mapping[str, Any],
    prefix: str,
) -> list[str]:
    """Log an evaluation to the trackers of the training run in ``run_dir``; the kinds logged to.

    The trackers are those of the run's saved ``config.yaml`` (:func:`run_logger_config`).
    Logged under ``prefix`` (e.g. ``eval/test``): each of ``tables`` (``{name: (headers,
    rows)}``; W&B: a table ``<prefix>/<name>``, ``**`` stripped; TensorBoard: its Markdown as
    text), each existing file of ``figures`` (an image ``<prefix>/<stem>``) and the numeric
    leaves of ``metrics`` (:func:`flat_scalars`; W&B: summary entries ``<prefix>/<key>``;
    TensorBoard: scalars), at the run's last global step (its ``metrics.json``). W&B continues the run's own run
    (:func:`wandb_run_id`, ``resume="allow"``) and is finished afterwards; TensorBoard writes
    into the run's latest log folder. CSV loggers get nothing. A tracker that fails is a
    warning; a run with no W&B or TensorBoard logger is a warning too.

    Returns:
        The tracker kinds logged to, in config order (``"wandb"``, ``"tensorboard"``).

    Raises:
        ConfigError: ``run_dir`` has no ``config.yaml``.
    """
    run_dir = Path(run_dir)
    nodes = run_logger_config(run_dir)
    kinds = {n: _node_kind(c) for n, c in nodes.items()}
    trackers = [(n, c, kinds[n]) for n, c in nodes.items() if kinds[n] != "other"]
    if not trackers:
        log.warning("track_run=%s: its config has no W&B or TensorBoard logger (%s): nothing "
                    "logged", run_dir, ", ".join(nodes) or "no logger")  # fmt: skip
        return []
    pictures = [Path(p) for p in figures if Path(p).is_file()]
    record = _EvalRecord(tables, pictures, flat_scalars(metrics), prefix, _run_step(run_dir))
    logged: list[str] = []
    for name, lg_cfg, kind in trackers:
        try:
            if kind == "wandb":
                _log_eval_wandb(lg_cfg, run_dir, record)
            else:
                _log_eval_tensorboard(lg_cfg, record)
        except Exception as exc:
            log.warning("%s (logger.%s of %s): evaluation not logged: %s: %s", kind, name,
                        run_dir, type(exc).__name__, exc)  # fmt: skip
            continue
        logged.append(kind)
    if not logged:
        log.warning("track_run=%s: every tracker failed: nothing logged", run_dir)
    return logged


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
    a record is one FULL chunk or FIRST, MIDDLE..., LAST. CRCs are not checked; a last chunk
    cut short (a log still being written) ends the records.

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
        if len(chunk) < length:  # a record still being written: the log ends before it
            return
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
        "summary": {key: value}, "run_id": str | None, "exit_code": int | None}``; values are
        decoded from JSON, nested keys joined by ``/``; ``summary`` holds the explicit summary
        updates (``run.summary.update``), the last value of each key.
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
    summary: dict[str, Any] = {}
    run_id: str | None = None
    exit_code: int | None = None
    for record in wandb_records(path):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            run_id = record.run.run_id or run_id
        elif kind == "summary":
            summary.update({(i.key or "/".join(i.nested_key)): json.loads(i.value_json)
                            for i in record.summary.update})  # fmt: skip
        elif kind == "history":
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
    return {"history": history, "config_keys": config_keys, "files": files, "summary": summary,
            "run_id": run_id, "exit_code": exit_code}  # fmt: skip
