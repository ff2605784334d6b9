"""An evaluation logged to the training run it evaluates (`scenegrasp eval ... track_run=<run>`), to that run's own trackers."""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenegrasp.config import ConfigError
from scenegrasp.training.tracking import _kind_of_class, _png_hwc, finish_wandb, wandb_overrides
from scenegrasp.utils.io import read_json
from scenegrasp.utils.markdown import markdown_table

__all__ = [
    "flat_scalars",
    "log_eval_to_run",
    "run_logger_config",
]

log = logging.getLogger(__name__)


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
