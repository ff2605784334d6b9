"""Sweeps through the one entry point: launchers, run folders, requeue/resume, Optuna, debug presets.

Every sweep here is ``scenegrasp train shapegrasp -m ...`` (``cli.main``) on the conftest's tiny
object set, ``experiment=stage1_tiny`` for one epoch (2 steps, seconds per job). The joblib and
submitit sweeps start worker processes (a torch import each): ~10-15 s apiece.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import Counter
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from scenegrasp import cli
from scenegrasp.config import ConfigError, compose_config
from scenegrasp.training.loggers import read_metrics_csv
from scenegrasp.training.train import (
    RunSummary,
    check_optimized_metric,
    optimized_metric,
    train_shapegrasp,
)

pytestmark = pytest.mark.usefixtures("clean_run_env")


def tiny(root: Path, *extra: str) -> list[str]:
    return ["experiment=stage1_tiny", "trainer=cpu", f"data.root={root}", "data.n_points=128",
            "model.model_config.n_points=128", "scale_figure.enabled=false",
            "trainer.max_epochs=1", *extra]  # fmt: skip


def _job_dirs(sweep: Path) -> list[Path]:
    return sorted((p for p in sweep.iterdir() if p.name.isdigit()), key=lambda p: int(p.name))


def _pids(job: Path) -> set[int]:
    """Process ids in a job's log (the file handler's format starts ``[time][pid][level]``)."""
    text = (job / "train_shapegrasp.log").read_text()
    return {int(m) for m in re.findall(r"^\[[^\]]+\]\[(\d+)\]", text, flags=re.M)}


def _logged_twice(job: Path) -> list:
    rows = read_metrics_csv(job / "csv" / "metrics.csv")
    seen = Counter(
        (r["step"], k) for r in rows for k, v in r.items() if v and k not in ("step", "epoch")
    )
    return [k for k, n in seen.items() if n > 1]


def _check_two_jobs(sweep: Path) -> list[dict]:
    jobs = _job_dirs(sweep)
    assert [j.name for j in jobs] == ["0", "1"]
    summaries = []
    for num, job in enumerate(jobs):
        summary = json.loads((job / "metrics.json").read_text())
        assert Path(summary["run_dir"]) == job.resolve()
        assert summary["global_step"] == 2 and summary["test"]["test/chamfer"] > 0
        assert OmegaConf.load(job / "config.yaml").seed == num
        assert (job / summary["best_checkpoint"]).is_file()
        summaries.append(summary)
    assert summaries[0]["test"] != summaries[1]["test"]  # two seeds, two different runs
    return summaries


# -- launchers ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("launcher", "target", "field", "value"),
    [
        ("parallel", "joblib_launcher.JoblibLauncher", "n_jobs", 2),
        ("local", "submitit_launcher.LocalLauncher", "timeout_min", 60),
        ("slurm", "submitit_launcher.SlurmLauncher", "max_num_timeout", 3),
    ],
)
def test_launcher_configs_extend_the_plugins_schemas(tmp_path, launcher, target, field, value):
    sets = ["hydra.launcher.partition=gpu", "hydra.launcher.gpus_per_node=4",
            "hydra.launcher.array_parallelism=8"] if launcher == "slurm" else []  # fmt: skip
    cfg = compose_config("train_shapegrasp", [f"hydra/launcher={launcher}", *sets],
                         output_dir=tmp_path, return_hydra_config=True)  # fmt: skip
    node = cfg.hydra.launcher
    assert node._target_.endswith(target) and node[field] == value
    if launcher != "parallel":
        assert node.submitit_folder == f"{cfg.hydra.sweep.dir}/.submitit/%j"  # logs per job id
    if launcher == "slurm":
        assert (node.partition, node.gpus_per_node, node.array_parallelism) == ("gpu", 4, 8)
        assert node.cpus_per_task == 8 and node.signal_delay_s == 120
    # the schema is the plugin's: a misspelt option is refused when composing
    with pytest.raises(Exception, match=r"partitionn|not in struct|Could not override"):
        compose_config("train_shapegrasp", [f"hydra/launcher={launcher}",
                                            "hydra.launcher.partitionn=gpu"],
                       output_dir=tmp_path)  # fmt: skip


def test_joblib_sweep_runs_two_jobs_in_worker_processes(tiny_object_set, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep"
    argv = ["train", "shapegrasp", "-m", "hydra/launcher=parallel", *tiny(tiny_object_set),
            "seed=0,1", f"hydra.sweep.dir={sweep}"]  # fmt: skip
    assert cli.main(argv) == 0
    _check_two_jobs(sweep)
    pids = [_pids(job) for job in _job_dirs(sweep)]
    assert all(p and os.getpid() not in p for p in pids)  # ran in joblib's workers, not here


@pytest.mark.slow  # two submitit job processes and an in-process requeue: ~20 s
def test_submitit_local_sweep_and_a_requeued_job_resumes_in_its_folder(
    tiny_object_set, tmp_path, monkeypatch
):
    """Both jobs finish in their own folders; then job 0 is requeued the way submitit does it on
    preemption (the launcher's checkpoint() -> the same submission, pickled, run again): it comes
    back to the same folder and resumes from its last.ckpt, with no duplicated log rows."""
    from submitit.core.utils import DelayedSubmission

    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep"
    argv = ["train", "shapegrasp", "-m", "hydra/launcher=local", *tiny(tiny_object_set),
            "seed=0,1", f"hydra.sweep.dir={sweep}"]  # fmt: skip
    assert cli.main(argv) == 0
    first = _check_two_jobs(sweep)
    submitted = {
        d.args[2]: (d, p)  # (overrides, dir key, job number, job id, singletons)
        for p in sorted((sweep / ".submitit").glob("*/*_submitted.pkl"))
        for d in [DelayedSubmission.load(p)]
    }
    assert sorted(submitted) == [0, 1]
    delayed, path = submitted[0]
    requeued = delayed._checkpoint_function()  # what the USR2 handler dumps before requeueing
    assert requeued is not None and requeued.args[2] == 0
    requeued.dump(tmp_path / "requeued.pkl")
    monkeypatch.setenv("SUBMITIT_EXECUTOR", "local")
    monkeypatch.setenv("SUBMITIT_LOCAL_JOB_ID", path.parent.name)  # requeue keeps the job id
    for var in ("SUBMITIT_LOCAL_NTASKS", "SUBMITIT_LOCAL_JOB_NUM_NODES"):
        monkeypatch.setenv(var, "1")
    for var in ("SUBMITIT_LOCAL_NODEID", "SUBMITIT_LOCAL_GLOBALID", "SUBMITIT_LOCAL_LOCALID"):
        monkeypatch.setenv(var, "0")
    result = DelayedSubmission.load(tmp_path / "requeued.pkl").result()
    summary = result.return_value
    assert Path(summary["run_dir"]) == (sweep / "0").resolve()
    assert summary["resumed_from"] == "checkpoints/last.ckpt"
    assert summary["global_step"] == first[0]["global_step"]
    assert [j.name for j in _job_dirs(sweep)] == ["0", "1"]  # no new folder
    assert not _logged_twice(sweep / "0")


@pytest.mark.slow  # a submitit job process, preempted and requeued once: ~40 s
def test_a_preempted_submitit_job_checkpoints_its_step_requeues_and_resumes(
    tiny_object_set, tmp_path, monkeypatch
):
    """The real chain, locally: USR2 to the job at step 2 (mid-epoch 2) -> CheckpointOnSignal
    writes last.ckpt at step 3 -> submitit's handler calls the launcher's checkpoint() and
    requeues (the local controller starts the job again) -> the job resumes in its folder from
    step 3 and ends at the uninterrupted step count, every row logged once."""
    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep"
    argv = ["train", "shapegrasp", "-m", "hydra/launcher=local",
            *tiny(tiny_object_set, "trainer.max_epochs=2"), "seed=0", f"hydra.sweep.dir={sweep}",
            "+callbacks.usr2._target_=scenegrasp.training.callbacks.FailAtStep",
            "+callbacks.usr2.step=2", "+callbacks.usr2.mode=usr2"]  # fmt: skip
    assert cli.main(argv) == 0
    [job] = _job_dirs(sweep)
    summary = json.loads((job / "metrics.json").read_text())
    assert summary["resumed_from"] == "checkpoints/last.ckpt"
    assert summary["global_step"] == 4  # 2 epochs of 2 steps (8 training items, batch 4)
    log = (job / "train_shapegrasp.log").read_text()
    assert re.search(r"signal received: wrote .*last\.ckpt at step 3", log), log[-3000:]
    assert re.search(r"resuming from .*last\.ckpt \(epoch \d+, step 3\)", log), log[-3000:]
    assert len(_pids(job)) == 2  # two processes: the preempted one and the requeued one
    submitit_logs = "".join(p.read_text() for p in (sweep / ".submitit").glob("*/*_log.err"))
    assert "Requeued job" in submitit_logs
    assert not _logged_twice(job)


def test_a_job_run_again_in_its_sweep_folder_resumes(tiny_object_set, tmp_path, monkeypatch):
    """A resubmitted sweep (hydra.sweep.dir=<its folder>): each job trains on from last.ckpt."""
    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep"
    argv = ["train", "shapegrasp", "-m", *tiny(tiny_object_set), "seed=0",
            f"hydra.sweep.dir={sweep}"]  # fmt: skip
    assert cli.main(argv) == 0
    assert cli.main([*argv, "trainer.max_epochs=2"]) == 0
    summary = json.loads((sweep / "0" / "metrics.json").read_text())
    assert summary["resumed_from"] == "checkpoints/last.ckpt" and summary["global_step"] == 4
    steps = [r["step"] for r in read_metrics_csv(sweep / "0" / "csv" / "metrics.csv")
             if r.get("train/loss")]  # fmt: skip
    assert steps == ["0", "1", "2", "3"]


# -- Optuna and the optimised metric -----------------------------------------------------------


def test_optuna_sweep_minimises_the_named_metric(tiny_object_set, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep"
    argv = ["train", "shapegrasp", "hparams_search=stage1_optuna", *tiny(tiny_object_set),
            "hydra.sweeper.n_trials=2", f"hydra.sweep.dir={sweep}"]  # fmt: skip
    assert cli.main(argv) == 0  # no -m: the preset sets hydra.mode=MULTIRUN
    values, lrs = [], []
    for job in _job_dirs(sweep):
        summary = json.loads((job / "metrics.json").read_text())
        opt = summary["optimized_metric"]
        assert opt["name"] == "val/chamfer" and opt["source"] == "best"
        assert opt["value"] == summary["best_score"] > 0
        values.append(opt["value"])
        lrs.append(OmegaConf.load(job / "config.yaml").model.optimizer.lr)
    assert len(values) == 2 and lrs[0] != lrs[1]  # two trials, two sampled learning rates
    results = OmegaConf.load(sweep / "optimization_results.yaml")
    assert results.best_value == pytest.approx(min(values))
    assert 1e-4 <= results.best_params["model.optimizer.lr"] <= 2e-3


@pytest.mark.parametrize(
    ("primary", "preset", "metric"),
    [("train_shapegrasp", "stage1_optuna", "val/chamfer"),
     ("train_scenegrasp", "stage2_optuna", "val/loss")],
)  # fmt: skip
def test_optuna_presets_search_keys_that_exist(tmp_path, primary, preset, metric):
    cfg = compose_config(primary, [f"hparams_search={preset}"], output_dir=tmp_path,
                         return_hydra_config=True)  # fmt: skip
    assert cfg.optimized_metric == metric and str(cfg.hydra.mode) == "RunMode.MULTIRUN"
    assert cfg.hydra.sweeper._target_.endswith("OptunaSweeper")
    assert cfg.hydra.sweeper.direction == "minimize"
    for key in cfg.hydra.sweeper.params:
        absent = object()  # a key may exist with a null default (loss.top_k)
        found = OmegaConf.select(cfg, key, default=absent)
        assert found is not absent, f"{preset} searches {key}: no such key"


def test_optimized_metric_comes_from_the_best_score_the_test_or_the_last_value():
    test, fit = {"test/gs_ap": 0.5}, {"val/chamfer": 0.3, "train/loss": 0.2}
    assert optimized_metric("val/chamfer", test, fit, "val/chamfer", 0.1)["value"] == 0.1  # best
    assert optimized_metric("test/gs_ap", test, fit, "val/chamfer", 0.1)["source"] == "test"
    assert optimized_metric("train/loss", test, fit, "val/chamfer", 0.1) == {
        "name": "train/loss", "value": 0.2, "source": "last"}  # fmt: skip
    summary = RunSummary(optimized_metric=optimized_metric("test/gs_ap", test, fit, None, None))
    assert float(summary) == 0.5
    assert math.isnan(float(RunSummary(optimized_metric={"name": "x", "value": None})))
    with pytest.raises(TypeError, match="set optimized_metric="):
        float(RunSummary(test={}))
    missing = RunSummary(optimized_metric=optimized_metric("val/nope", test, fit, None, None))
    missing.logged_keys = ("test/gs_ap", "val/chamfer")
    with pytest.raises(ConfigError, match=r"'val/nope' was not logged.*test/gs_ap, val/chamfer"):
        check_optimized_metric(missing)


# -- debug presets -----------------------------------------------------------------------------


def test_profiler_preset_writes_a_report(tiny_object_set, tmp_path):
    cfg = compose_config("train_shapegrasp", tiny(tiny_object_set, "debug=profiler"),
                         output_dir=tmp_path)  # fmt: skip
    assert cfg.trainer.detect_anomaly is False and cfg.trainer.limit_train_batches == 20
    train_shapegrasp(cfg)
    report = (tmp_path / "profile" / "fit-profile.txt").read_text()
    assert "run_training_batch" in report and "Total" in report
    assert (tmp_path / "profile" / "test-profile.txt").is_file()
