"""Experiment tracking: what an offline W&B run and TensorBoard hold, W&B after a failed job.

Runs on the conftest's tiny object set (``experiment=stage1_tiny``, 2 steps per epoch) with
``logger=many`` (CSV, TensorBoard, W&B offline into the run folder; W&B's own folders pointed into
``tmp_path``). The offline ``.wandb`` file is read back with
:func:`~scenegrasp.training.tracking.read_wandb_history` (no network, no wandb service).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scenegrasp import cli
from scenegrasp.config import compose_config
from scenegrasp.training.loggers import read_metrics_csv
from scenegrasp.training.tracking import metrics_table, read_wandb_history, wandb_records
from scenegrasp.training.train import train_shapegrasp
from scenegrasp.utils.markdown import markdown_table

pytestmark = pytest.mark.usefixtures("clean_run_env")


@pytest.fixture
def wandb_home(tmp_path, monkeypatch, wandb_offline_env) -> None:
    wandb_offline_env(monkeypatch, tmp_path / "wandb_home")


def tiny(root: Path, *extra: str) -> list[str]:
    return ["experiment=stage1_tiny", "trainer=cpu", f"data.root={root}", "data.n_points=128",
            "model.model_config.n_points=128", *extra]  # fmt: skip


def _offline_run(run_dir: Path) -> Path:
    [run] = (run_dir / "wandb").glob("offline-run-*")
    return run


@pytest.fixture(scope="module")
def tracked(tiny_object_set, tmp_path_factory, wandb_offline_env) -> dict:
    """One 2-epoch run with every logger (and the scale figure)."""
    tmp = tmp_path_factory.mktemp("tracked")
    with pytest.MonkeyPatch.context() as monkeypatch:
        wandb_offline_env(monkeypatch, tmp / "wandb_home")
        cfg = compose_config("train_shapegrasp", tiny(tiny_object_set, "logger=many"),
                             output_dir=tmp / "run")  # fmt: skip
        return {"run_dir": tmp / "run", "summary": train_shapegrasp(cfg)}


def test_wandb_offline_files_hold_metrics_config_figure_and_table(tracked):
    import wandb

    run_dir, summary = tracked["run_dir"], tracked["summary"]
    assert wandb.run is None  # finished
    offline = read_wandb_history(_offline_run(run_dir))
    assert offline["exit_code"] == 0
    history = offline["history"]
    # every training step's loss, as the CSV logger has it
    csv_loss = {int(r["step"]): float(r["train/loss"])
                for r in read_metrics_csv(run_dir / "csv" / "metrics.csv") if r.get("train/loss")}  # fmt: skip
    wb_loss = {int(h["trainer/global_step"]): h["train/loss"] for h in history if "train/loss" in h}
    assert sorted(wb_loss) == sorted(csv_loss) == [0, 1, 2, 3]
    assert wb_loss == pytest.approx(csv_loss, rel=1e-6)
    # validation and test metrics
    assert sum("val/chamfer" in h for h in history) == 2
    [test] = [h for h in history if "test/chamfer" in h]
    assert test["test/chamfer"] == pytest.approx(summary["test"]["test/chamfer"], rel=1e-6)
    # hyper-parameters: the resolved config (top-level groups) and the module's own
    assert {"model", "loss", "data", "trainer", "seed", "model_config", "loss_config"} <= set(
        offline["config_keys"]
    )
    # the config file, the scale figure and the per-category test table
    files = offline["files"]
    assert "resolved_config.yaml" in files
    assert any(f.startswith("media/images/figures/scale_figure") for f in files)
    [table_file] = [f for f in files if f.startswith("media/table/tables/test")]
    table = json.loads((_offline_run(run_dir) / "files" / table_file).read_text())
    assert table["columns"][:2] == ["category", "approach_err_deg"]
    assert [r[0] for r in table["data"]] == ["all", "can", "mug"]
    chamfer = table["columns"].index("chamfer")
    assert table["data"][0][chamfer] == pytest.approx(summary["test"]["test/chamfer"])
    saved = (_offline_run(run_dir) / "files" / "resolved_config.yaml").read_text()
    assert saved == (run_dir / "config.yaml").read_text()


def test_a_log_cut_anywhere_reads_as_a_prefix_of_its_records_and_the_finish_wait_ends(
    tracked, tmp_path, caplog
):
    """wandb-core may still be writing the log when it is read: a cut file gives the records
    written so far (never a garbled one), and waiting for an exit record that never comes ends
    with a warning after its timeout."""
    from scenegrasp.training import tracking

    log = next(_offline_run(tracked["run_dir"]).glob("*.wandb")).read_bytes()
    whole = [r.SerializeToString() for r in wandb_records_of(log, tmp_path / "whole.wandb")]
    assert len(whole) > 10
    for cut in range(7, len(log), 97):
        part = [r.SerializeToString() for r in wandb_records_of(log[:cut], tmp_path / "cut.wandb")]
        assert part == whole[: len(part)], cut
    no_exit = tmp_path / "no_exit.wandb"
    no_exit.write_bytes(log[:4096])
    with caplog.at_level("WARNING", logger=tracking.__name__):
        tracking._wait_for_exit_record(no_exit, timeout_s=0.2)
    assert "no exit record" in caplog.text
    caplog.clear()
    tracking._wait_for_exit_record(tmp_path / "whole.wandb", timeout_s=0.2)
    assert not caplog.text


def wandb_records_of(data: bytes, path: Path) -> list:
    path.write_bytes(data)
    return list(wandb_records(path))


def test_tensorboard_holds_scalars_the_figure_the_config_and_the_table(tracked):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tracked["run_dir"] / "tensorboard"), size_guidance={"images": 0})
    acc.Reload()
    tags = acc.Tags()
    assert {"train/loss", "val/chamfer", "test/chamfer"} <= set(tags["scalars"])
    assert [e.step for e in acc.Scalars("train/loss")] == [0, 1, 2, 3]
    assert tags["images"] == ["figures/scale_figure"]
    image = acc.Images("figures/scale_figure")[0]
    assert image.width > 100 and image.height > 100
    assert {"config/text_summary", "tables/test/text_summary"} <= set(tags["tensors"])
    table = acc.Tensors("tables/test/text_summary")[0].tensor_proto.string_val[0].decode()
    assert table.startswith("| category |") and "| mug |" in table


def test_a_crashed_job_finishes_wandb_as_failed_and_the_next_job_runs(
    tiny_object_set, tmp_path, monkeypatch, wandb_home
):
    """A 2-job sweep in one process: job 0 raises at step 1, job 1 trains. Job 0's W&B run is
    closed with exit code 1, job 1 gets a run of its own (exit code 0)."""
    import wandb

    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep"
    argv = ["train", "shapegrasp", "-m", *tiny(tiny_object_set, "logger=wandb",
            "scale_figure.enabled=false", "trainer.max_epochs=1"),
            "+callbacks.fail._target_=scenegrasp.training.callbacks.FailAtStep",
            "+callbacks.fail.step=1,null", f"hydra.sweep.dir={sweep}"]  # fmt: skip
    assert cli.main(argv) == 1  # the sweep reports the failed job
    assert wandb.run is None
    failed, ok = (read_wandb_history(_offline_run(sweep / n)) for n in ("0", "1"))
    assert failed["exit_code"] == 1 and ok["exit_code"] == 0
    assert [h["train/loss"] for h in failed["history"] if "train/loss" in h][:1]  # step 0 logged
    assert not (sweep / "0" / "metrics.json").exists()
    assert json.loads((sweep / "1" / "metrics.json").read_text())["global_step"] == 2
    assert _offline_run(sweep / "0").name[-15:] != _offline_run(sweep / "1").name[-15:]


def test_metrics_table_rows_per_category():
    metrics = {"test/chamfer": 1.0, "test/chamfer/mug": 2.0, "test/gs_ap": 0.5,
               "test/gs_ap/can": 0.25, "val/chamfer": 9.0}  # fmt: skip
    columns, rows = metrics_table(metrics)
    assert columns == ["category", "chamfer", "gs_ap"]
    assert rows == [["all", 1.0, 0.5], ["can", None, 0.25], ["mug", 2.0, None]]
    assert markdown_table(columns, rows).splitlines()[2:4] == [
        "| all | 1 | 0.5 |", "| can | - | 0.25 |"]  # fmt: skip
