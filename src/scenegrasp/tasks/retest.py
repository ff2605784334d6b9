"""Re-evaluate a finished training run from its folder: its saved config and a checkpoint.

A run folder of ``scenegrasp train shapegrasp`` or ``scenegrasp train scenegrasp`` holds all it
takes: ``config.yaml`` (the resolved config: data, model, loss, seed), ``checkpoints/`` and
``metrics.json`` (which names the best checkpoint). :func:`run_retest` rebuilds the datamodule
and the module from that config (the same builders as training), loads the checkpoint and runs
the test loop in one process, into a NEW run folder (the source run is only read)::

    scenegrasp retest run_dir=outputs/train_shapegrasp/runs/<time>
    scenegrasp retest run_dir=<run> checkpoint=last
    scenegrasp retest run_dir=<run> \\
        "overrides=['data.root=/data/objects_v2']"                 # the data moved

``overrides`` are
dot-list assignments applied to the saved config before anything is built, e.g. another data
root or split, ``trainer.accelerator=gpu`` (quoted in the list: ``=`` is Hydra syntax). The
test runs on one device (``devices=1``, ``strategy=auto``) unless overridden: a distributed
sampler would pad the test set with repeated items. The new folder gets ``metrics.json``: the
test metrics, the checkpoint, the source run and its original test metrics
(``original_test``) for comparison, and ``source_config.yaml`` (the config that was tested).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, open_dict

from scenegrasp.config import ConfigError
from scenegrasp.utils.io import read_json, write_json_atomic, write_resolved_config
from scenegrasp.utils.run_folder import find_checkpoint, load_run_config

log = logging.getLogger(__name__)

__all__ = ["RETEST_FORMAT_VERSION", "find_checkpoint", "load_run_config", "run_retest"]

RETEST_FORMAT_VERSION = 1


def _check_checkpoint(path: Path, module: Any, task: str) -> None:
    from scenegrasp.models.scene_module import check_scene_checkpoint_config
    from scenegrasp.models.shape_grasp_module import check_checkpoint_model_config, read_checkpoint

    check = check_scene_checkpoint_config if task == "train_scenegrasp" else (
        check_checkpoint_model_config
    )  # fmt: skip
    try:
        check(read_checkpoint(path), module.model_config, str(path))
    except ValueError as exc:
        raise ConfigError(f"checkpoint does not fit the run's config: {exc}") from exc


def _build(cfg: DictConfig, task: str) -> tuple[Any, Any]:
    if task == "train_scenegrasp":
        from scenegrasp.training.train_scene import build_scenegrasp

        return build_scenegrasp(cfg)
    from scenegrasp.training.train import build_shapegrasp

    return build_shapegrasp(cfg)


def run_retest(cfg: DictConfig) -> dict[str, Any]:
    """Test a checkpoint of the run ``cfg.run_dir`` with its saved config (``conf/retest.yaml``).

    Returns:
        what ``metrics.json`` of this run holds: ``test`` (metric -> value, ``None`` where not
        finite), ``checkpoint``, ``source_run_dir``, ``source_task``, ``overrides``,
        ``original_test`` (the source run's own test metrics, ``None`` without them).
    """
    import lightning.pytorch as pl
    from hydra.utils import instantiate

    from scenegrasp.training.engine import _json_value

    if cfg.get("run_dir") in (None, "", "???"):
        raise ConfigError("run_dir is required: the training run folder to re-test")
    run_dir = Path(str(cfg.run_dir)).expanduser().resolve()
    if not run_dir.is_dir():
        raise ConfigError(f"run_dir={cfg.run_dir}: no such folder")
    out_dir = Path(str(cfg.paths.output_dir)).resolve()
    if out_dir == run_dir:
        raise ConfigError("the re-test writes into its own run folder, not into run_dir")
    overrides = [str(o) for o in (cfg.get("overrides") or [])]
    saved = load_run_config(run_dir, overrides)
    task = str(saved.task_name)
    ckpt = find_checkpoint(run_dir, str(cfg.get("checkpoint") or "best"))
    with open_dict(saved):
        saved.paths.output_dir = str(out_dir)
        saved.trainer.default_root_dir = str(out_dir)
    write_resolved_config(saved, out_dir / "source_config.yaml")

    pl.seed_everything(int(saved.get("seed", 0)), workers=True)
    datamodule, module = _build(saved, task)
    _check_checkpoint(ckpt, module, task)
    trainer = instantiate(saved.trainer, logger=False, callbacks=[], enable_checkpointing=False)
    with warnings.catch_warnings():  # the training callbacks are not needed to test
        warnings.filterwarnings("ignore", message=r"Be aware that when using `ckpt_path`")
        results = trainer.test(module, datamodule=datamodule, ckpt_path=str(ckpt))
    test = {k: _json_value(v) for k, v in (results[0] if results else {}).items()}

    original = run_dir / "metrics.json"
    original_test = read_json(original).get("test") if original.is_file() else None
    summary = {
        "format_version": RETEST_FORMAT_VERSION,
        "source_run_dir": str(run_dir),
        "source_task": task,
        "checkpoint": str(ckpt),
        "overrides": overrides,
        "test": test,
        "original_test": original_test if isinstance(original_test, Mapping) else None,
    }
    write_json_atomic(out_dir / "metrics.json", summary)
    log.info("re-tested %s (%s): %s", run_dir, ckpt.name,
             {k: v for k, v in test.items() if k.count("/") == 1})  # fmt: skip
    return summary


#: The CLI row this task wants (``scenegrasp retest``), until then ``python -m`` runs it.
COMMAND = (
    "retest", None, "retest", "scenegrasp.training.retest:run_retest",
    "re-evaluate a finished training run from its saved config and a checkpoint",
)  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m scenegrasp.tasks.retest run_dir=<run> [key=value ...]``: the exit status."""
    import sys

    from scenegrasp.cli import Command, run_command

    args = list(sys.argv[1:] if argv is None else argv)
    return run_command(Command(*COMMAND), args)


if __name__ == "__main__":
    raise SystemExit(main())
