"""``scenegrasp eval ... track_run=<run folder>``: the eval's tables, plots and metrics in the
training run's own trackers.

The "training run" is made cheaply: a composed ``train_shapegrasp`` config (``logger=many``, the
TensorBoard logger with ``version: null`` so that it writes a ``version_0`` folder) saved as the
run's ``config.yaml``, its loggers built by :func:`~scenegrasp.training.train.build_loggers` (the
code path of a real run) and one metric logged. The eval runs ``predictions=oracle`` on a tiny
generated split; the offline ``.wandb`` files are read back with
:func:`~scenegrasp.training.tracking.read_wandb_history`, TensorBoard with its
``EventAccumulator``.
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import pytest

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.tasks.eval import run_eval
from scenegrasp.training.eval_tracking import flat_scalars
from scenegrasp.training.tracking import (
    finish_wandb,
    read_wandb_history,
    wandb_run_id,
)
from scenegrasp.training.train import build_loggers
from scenegrasp.utils.io import read_json, write_json_atomic, write_resolved_config

pytestmark = pytest.mark.usefixtures("clean_run_env")

TABLES = ("table_pose", "table_shape", "table_grasps")


def _training_run(run_dir: Path, *overrides: str, global_step: int = 7) -> Path:
    """A run folder as ``scenegrasp train`` leaves it: config.yaml, metrics.json, tracker logs."""
    cfg = compose_config("train_shapegrasp", list(overrides), output_dir=run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, run_dir / "config.yaml")
    loggers = build_loggers(cfg.logger, run_dir.resolve(), None)
    for logger in loggers:
        logger.log_metrics({"train/loss": 0.5}, step=global_step)
        logger.save()
    finish_wandb(loggers)
    for logger in loggers:
        if type(logger).__name__ == "TensorBoardLogger":
            logger.experiment.close()
    write_json_atomic(run_dir / "metrics.json", {"global_step": global_step})
    return run_dir


def _eval_cfg(tmp: Path, root: Path, *overrides: str):
    return compose_config("eval", [f"root={root}", "split=test", "shape.n_gt_points=128",
                                   "oracle.n_points=128", f"out_dir={tmp / 'eval'}", *overrides],
                          output_dir=tmp / "eval_run")  # fmt: skip


@pytest.fixture(scope="module")
def scene_root(make_scene_root):
    return make_scene_root("eval_tracking_scenes", "scenes.splits={train: 0, val: 0, test: 2}",
                           "scenes.config.layout.n_objects=[2,2]")  # fmt: skip


@pytest.fixture(scope="module")
def tracked(scene_root, tmp_path_factory, wandb_offline_env) -> dict:
    """A W&B + TensorBoard + CSV training run, then an oracle eval logged to it."""
    tmp = tmp_path_factory.mktemp("eval_tracking")
    with pytest.MonkeyPatch.context() as monkeypatch:
        wandb_offline_env(monkeypatch, tmp / "wandb_home")
        run_dir = _training_run(tmp / "run", "logger=many", "logger.tensorboard.version=null")
        first = sorted((run_dir / "wandb").glob("offline-run-*"))
        out = run_eval(_eval_cfg(tmp, scene_root, f"track_run={run_dir}"))
    metrics = read_json(out / "metrics.json")
    return {"run_dir": run_dir, "out": out, "first": first, "metrics": metrics}


def test_wandb_continues_the_training_run_with_tables_plots_and_summary(tracked):
    import wandb

    run_dir, metrics = tracked["run_dir"], tracked["metrics"]
    assert wandb.run is None  # finished
    [train_run] = tracked["first"]
    runs = sorted((run_dir / "wandb").glob("offline-run-*"))
    assert train_run in runs
    [eval_run] = [r for r in runs if r != train_run]  # offline: a second folder, same run id
    train, ev = read_wandb_history(train_run), read_wandb_history(eval_run)
    assert train["run_id"] == ev["run_id"] == wandb_run_id(run_dir)
    assert eval_run.name.endswith(ev["run_id"])
    assert ev["exit_code"] == 0
    # the three tables, bold stripped, and the two plots
    row = {k: v for h in ev["history"] for k, v in h.items()}  # media rows: nested keys
    for key in (f"eval/test/{t}" for t in TABLES):
        assert row[f"{key}/_type"] == "table-file"
    for key in ("eval/test/pose_map", "eval/test/success_coverage"):
        assert row[f"{key}/_type"] == "images/separated"
    assert {h["trainer/global_step"] for h in ev["history"]} == {7}  # the run's last step
    [pose_file] = [f for f in ev["files"] if f.startswith("media/table/eval/test/table_pose")]
    table = json.loads((eval_run / "files" / pose_file).read_text())
    with (Path(tracked["out"]) / "table_pose.csv").open(newline="") as f:
        headers, *rows = list(csv.reader(f))  # the eval's own table, bold stripped
    assert table["columns"] == headers
    assert table["data"] == rows
    assert any(f.startswith("media/images/eval/test/pose_map") for f in ev["files"])
    # the metrics as summary entries
    summary = ev["summary"]
    assert summary["eval/test/pose/iou50"] == pytest.approx(metrics["pose"]["iou50"])
    chamfer = metrics["shape"]["chamfer/mean"]
    assert summary["eval/test/shape/chamfer/mean"] == pytest.approx(chamfer)
    assert summary["eval/test/frames"] == metrics["frames"] > 0
    assert not any(k.startswith("eval/test/pose/curves") for k in summary)  # lists left out
    assert "eval/test/split" not in summary and "eval/test/missing_frames" not in summary


def test_tensorboard_writes_into_the_runs_version_folder(tracked):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb_root = tracked["run_dir"] / "tensorboard"
    assert [p.name for p in tb_root.iterdir()] == ["version_0"]  # no new version folder
    acc = EventAccumulator(str(tb_root / "version_0"), size_guidance={"images": 0, "tensors": 0})
    acc.Reload()
    tags = acc.Tags()
    assert "train/loss" in tags["scalars"]  # the training run's own events are still there
    assert {f"eval/test/{t}/text_summary" for t in TABLES} <= set(tags["tensors"])
    text = acc.Tensors("eval/test/table_pose/text_summary")[0].tensor_proto.string_val[0].decode()
    assert text == (Path(tracked["out"]) / "table_pose.md").read_text()
    [iou50] = acc.Scalars("eval/test/pose/iou50")
    assert iou50.step == 7  # the training run's last step
    assert iou50.value == pytest.approx(tracked["metrics"]["pose"]["iou50"])
    assert {"eval/test/pose_map", "eval/test/success_coverage"} <= set(tags["images"])


def test_a_folder_without_config_yaml_fails_before_evaluating(tmp_path, monkeypatch):
    import scenegrasp.tasks.eval as run

    def never(cfg):
        raise AssertionError("evaluated")

    monkeypatch.setattr(run, "evaluate_split", never)
    missing = tmp_path / "not_a_run"
    missing.mkdir()
    cfg = _eval_cfg(tmp_path, tmp_path / "no_root", f"track_run={missing}")
    with pytest.raises(ConfigError, match=str(missing / "config.yaml")):
        run_eval(cfg)


def test_a_csv_only_run_gets_nothing_and_a_warning(tmp_path, scene_root, caplog):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    cfg = compose_config("train_shapegrasp", ["logger=csv"], output_dir=run_dir)
    write_resolved_config(cfg, run_dir / "config.yaml")
    before = sorted(run_dir.iterdir())
    with caplog.at_level(logging.WARNING, logger="scenegrasp.training.tracking"):
        out = run_eval(_eval_cfg(tmp_path, scene_root, f"track_run={run_dir}"))
    assert (out / "metrics.json").is_file()
    assert sorted(run_dir.iterdir()) == before  # nothing written into the run
    assert any("nothing logged" in r.getMessage() and str(run_dir) in r.getMessage()
               for r in caplog.records)  # fmt: skip


def test_flat_scalars_keeps_finite_numbers_only():
    import numpy as np

    metrics = {"a": 1, "b": {"c": np.float32(0.5), "d": [1, 2], "e": "x", "f": True,
               "g": float("nan"), "h": {"i": np.int64(3)}}, "j": None, "k": float("inf")}  # fmt: skip
    flat = flat_scalars(metrics)
    assert flat == {"a": 1, "b/c": 0.5, "b/h/i": 3}
    assert all(type(v) in (int, float) for v in flat.values())


def test_a_failing_tracker_is_a_warning_and_the_others_still_log(tmp_path, scene_root, caplog):
    """W&B cannot be built (a bad ``_target_``): warned; TensorBoard (``version: ""``, no
    version folder) gets the eval all the same."""
    from omegaconf import OmegaConf

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    cfg = compose_config("train_shapegrasp", ["logger=many"], output_dir=run_dir)
    cfg.logger.wandb._target_ = "scenegrasp.no_such_module.WandbLogger"
    write_resolved_config(cfg, run_dir / "config.yaml")
    assert OmegaConf.load(run_dir / "config.yaml").logger.tensorboard.version == ""
    with caplog.at_level(logging.WARNING, logger="scenegrasp.training.tracking"):
        run_eval(_eval_cfg(tmp_path, scene_root, f"track_run={run_dir}"))
    assert any(r.getMessage().startswith("wandb (logger.wandb of") for r in caplog.records)
    assert not (run_dir / "wandb").exists()
    [events] = (run_dir / "tensorboard").glob("events.out.tfevents.*")  # no version_N folder
    assert events.stat().st_size > 1000
