"""Stage-1 training end to end on a tiny real object set: run folder, resume, checkpoints, configs.

The object set is made once per module by the real pipeline (``generate_object_set``, the
``tiny`` preset with a coarse labeller: 2 categories x (2 train + 1 val + 1 test) instances x 2
scales, 256 points, ~2 s); training uses ``experiment=stage1_tiny`` (a tiny network, batch 4:
2 steps per epoch, seconds per run).
"""

from __future__ import annotations

import csv
import json
import shutil
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import yaml
from omegaconf import OmegaConf

from scenegrasp import cli
from scenegrasp.config import ConfigError, compose_config
from scenegrasp.losses.shape_grasp import ShapeGraspLossConfig
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig
from scenegrasp.models.shape_grasp_module import (
    ShapeGraspModule,
    load_shapegrasp_checkpoint,
    load_shapegrasp_weights,
    model_config_differences,
)
from scenegrasp.tasks.generate_objects import generate_object_set
from scenegrasp.training.train import config_differences, resolve_ckpt_path, train_shapegrasp
from scenegrasp.utils.io import stable_hash

REPO_CONF = Path(__file__).resolve().parents[3] / "conf"
TINY_STEPS_PER_EPOCH = 2  # 4 train instances x 2 scales, batch 4


pytestmark = pytest.mark.usefixtures("clean_run_env")


@pytest.fixture(scope="module")
def object_root(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("objects") / "tiny"
    cfg = compose_config(
        "generate_objects",
        ["objects=tiny", "labeller=fast", "labeller.n_points=256", "labeller.n_approaches=4",
         "labeller.sdf_resolution=32", "objects.distractors.train=0", f"out_dir={out}",
         "workers=0", "preview.enabled=false"],
        output_dir=out.parent / "gen_run",
    )  # fmt: skip
    return generate_object_set(cfg)


def _cfg(run_dir: Path, root: Path, *overrides: str):
    return compose_config(
        "train_shapegrasp",
        ["experiment=stage1_tiny", "trainer=cpu", f"data.root={root}",
         "scale_figure.enabled=false", *overrides],
        output_dir=run_dir,
    )  # fmt: skip


def _csv_rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "csv" / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _logged(rows: list[dict[str, str]]) -> Counter:
    """How often each (step, key) was logged."""
    return Counter((r["step"], k) for r in rows for k, v in r.items() if v != "" and k != "step")


@pytest.fixture(scope="module")
def trained(object_root, tmp_path_factory) -> dict:
    """One uninterrupted 2-epoch run (with the scale figure)."""
    run_dir = tmp_path_factory.mktemp("run_full")
    summary = train_shapegrasp(_cfg(run_dir, object_root, "scale_figure.enabled=true"))
    return {"run_dir": run_dir, "summary": summary}


# -- a full run --------------------------------------------------------------------------------


def test_run_writes_checkpoints_metrics_logs_and_config(trained):
    run_dir, summary = trained["run_dir"], trained["summary"]
    assert summary["global_step"] == 2 * TINY_STEPS_PER_EPOCH and summary["epochs"] == 2
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
    best = run_dir / summary["best_checkpoint"]
    assert best.is_file() and best.name != "last.ckpt"
    on_disk = json.loads((run_dir / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    for key in ("test/loss", "test/chamfer", "test/chamfer_cm", "test/gs_ap", "test/gs_acc",
                "test/width_acc", "test/width_acc_1bin", "test/approach_err_deg",
                "test/baseline_err_deg",
                "test/gs_ap_object", "test/gs_ece", "test/gs_brier", "test/gs_acc_all_negative",
                "test/prior_gs_ap", "test/prior_gs_ap_object", "test/prior_gs_ece"):  # fmt: skip
        assert key in summary["test"], key
    assert 0 < summary["test"]["test/prior_gs_ap"] <= 1  # the baseline row, on the same items
    assert "val/prior_gs_ap" in _csv_rows(run_dir)[0]
    assert summary["test"]["test/chamfer"] > 0
    assert summary["monitor"] == "val/chamfer" and summary["best_score"] > 0
    rows = _csv_rows(run_dir)
    train_steps = [int(r["step"]) for r in rows if r.get("train/loss")]
    assert train_steps == list(range(2 * TINY_STEPS_PER_EPOCH))  # log_every_n_steps=1
    assert {"train/loss_shape", "train/gate_fraction", "train/lr", "val/loss", "val/chamfer",
            "test/chamfer"} <= set(rows[0])  # fmt: skip
    saved = OmegaConf.load(run_dir / "config.yaml")  # resolved, no hydra node
    assert saved.model.model_config.n_points == 256 and "hydra" not in saved
    assert (run_dir / "scale_figure.png").stat().st_size > 0


def test_checkpoint_holds_plain_hyperparameters_only(trained):
    run_dir = trained["run_dir"]
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)  # no pickles
    hp = ckpt["hyper_parameters"]
    assert hp["model_config"]["embedding_dim"] == 16
    assert hp["optimizer"] == {"_target_": "torch.optim.Adam", "lr": 1e-3, "weight_decay": 0.0}
    assert ckpt["scenegrasp"]["run_config"]["task_name"] == "train_shapegrasp"
    text = (run_dir / "csv" / "hparams.yaml").read_text()
    assert "!!python" not in text
    assert yaml.safe_load(text)["model_config"]["decoder_widths"] == [64, 128]


def test_best_checkpoint_loads_with_its_config(trained):
    run_dir, summary = trained["run_dir"], trained["summary"]
    expected = ShapeGraspAEConfig(**OmegaConf.load(run_dir / "config.yaml").model.model_config)
    module = load_shapegrasp_checkpoint(run_dir / summary["best_checkpoint"], expected)
    assert isinstance(module, ShapeGraspModule) and not module.training
    out = module(torch.rand(3, 50, 3) - 0.5, torch.tensor([0.1, 0.2, 0.3]))
    assert out.points.shape == (3, 256, 3) and out.width_logits.shape == (3, 256, 10)

    net = ShapeGraspAE(expected)
    load_shapegrasp_weights(net, run_dir / summary["best_checkpoint"])
    for (name, a), b in zip(net.state_dict().items(), module.model.state_dict().values()):
        assert torch.equal(a, b), name


def test_incompatible_checkpoint_names_the_differing_fields(trained):
    ckpt = trained["run_dir"] / "checkpoints" / "last.ckpt"
    saved = ShapeGraspAEConfig(
        **OmegaConf.load(trained["run_dir"] / "config.yaml").model.model_config
    )
    other = replace(saved, embedding_dim=32, decoder_widths=(64,))
    with pytest.raises(ValueError, match=r"embedding_dim: checkpoint 16, expected 32") as err:
        load_shapegrasp_checkpoint(ckpt, other)
    assert "decoder_widths" in str(err.value) and "n_points" not in str(err.value)
    # weights into a network of other sizes: the fields and the tensor shapes are named
    with pytest.raises(ValueError, match="embedding_dim") as err:
        load_shapegrasp_weights(ShapeGraspAE(other), ckpt)
    assert "shape" in str(err.value) or "checkpoint (" in str(err.value)
    # a runtime-only field is no incompatibility
    assert model_config_differences(saved, replace(saved, check_inputs=False)) == []


def test_resume_with_another_model_config_is_refused(trained, object_root, tmp_path):
    ckpt = tmp_path / "other.ckpt"
    shutil.copy(trained["run_dir"] / "checkpoints" / "last.ckpt", ckpt)
    cfg = _cfg(tmp_path / "run", object_root, f"ckpt_path={ckpt}",
               "model.model_config.encoder_point_widths=[8,16]")  # fmt: skip
    with pytest.raises(ConfigError, match=r"cannot resume: .*encoder_point_widths: checkpoint"):
        train_shapegrasp(cfg)


# -- resume --------------------------------------------------------------------------------


def test_resumed_run_matches_an_uninterrupted_one(trained, object_root, tmp_path, monkeypatch):
    """1 epoch, then the documented resume (the same command, hydra.run.dir=<that run>) to 2."""
    monkeypatch.chdir(tmp_path)
    run_dir = tmp_path / "run"
    base = ["train", "shapegrasp", "experiment=stage1_tiny", "trainer=cpu",
            f"data.root={object_root}", "scale_figure.enabled=false", f"hydra.run.dir={run_dir}"]  # fmt: skip
    assert cli.main([*base, "trainer.max_epochs=1"]) == 0
    first = json.loads((run_dir / "metrics.json").read_text())
    assert first["global_step"] == TINY_STEPS_PER_EPOCH and first["resumed_from"] is None

    assert cli.main([*base, "trainer.max_epochs=2"]) == 0
    second = json.loads((run_dir / "metrics.json").read_text())
    assert second["resumed_from"] == "checkpoints/last.ckpt"
    assert second["global_step"] == trained["summary"]["global_step"]
    assert second["epochs"] == trained["summary"]["epochs"]

    resumed, full = _logged(_csv_rows(run_dir)), _logged(_csv_rows(trained["run_dir"]))
    twice = [k for k, n in resumed.items() if n > 1 and k[1] != "epoch"]  # epoch: on every row
    assert not twice, twice
    assert resumed == full  # the same steps and keys as the uninterrupted run


def _interrupted_run(object_root: Path, tmp_path: Path, step: int, mode: str):
    """``scenegrasp train shapegrasp`` (stage1_tiny, 2 epochs) in a subprocess, FailAtStep
    ``mode`` at ``step``; returns (the finished process, its run folder, the command)."""
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    base = ["train", "shapegrasp", "experiment=stage1_tiny", "trainer=cpu",
            f"data.root={object_root}", "scale_figure.enabled=false", f"hydra.run.dir={run_dir}"]  # fmt: skip
    fail = ["+callbacks.fail._target_=scenegrasp.training.callbacks.FailAtStep",
            f"+callbacks.fail.step={step}", f"+callbacks.fail.mode={mode}"]  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "scenegrasp.cli", *base, *fail], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    return proc, run_dir, base


def test_run_killed_mid_epoch_resumes_to_the_same_steps_and_logs(
    trained, object_root, tmp_path, monkeypatch
):
    """SIGKILL at step 3 (epoch 2; last.ckpt is from step 2), then the same command again: the
    run ends at the uninterrupted run's step with each (step, key) logged once. The kill leaves
    no chance to flush: the rows up to the checkpoint must be on disk already (Lightning saves
    the loggers after every log call; a version that buffers them would lose those rows)."""
    import signal

    monkeypatch.chdir(tmp_path)
    proc, run_dir, base = _interrupted_run(object_root, tmp_path, 3, "kill")
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    assert not (run_dir / "metrics.json").exists()
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == TINY_STEPS_PER_EPOCH
    on_disk = {int(r["step"]) for r in _csv_rows(run_dir) if r.get("train/loss")}
    assert {0, 1} <= on_disk  # on disk before the kill, not lost with the process

    assert cli.main(base) == 0
    summary = json.loads((run_dir / "metrics.json").read_text())
    assert summary["resumed_from"] == "checkpoints/last.ckpt"
    assert summary["global_step"] == trained["summary"]["global_step"] == 2 * TINY_STEPS_PER_EPOCH
    resumed, full = _logged(_csv_rows(run_dir)), _logged(_csv_rows(trained["run_dir"]))
    assert not [k for k, n in resumed.items() if n > 1 and k[1] != "epoch"]
    assert resumed == full


def test_preemption_signal_checkpoints_the_step_then_ends_the_run_and_it_resumes(
    trained, object_root, tmp_path, monkeypatch
):
    """SIGUSR2 (SLURM's warning before a preemption) at the start of step 2, epoch 2's first:
    the default callbacks write last.ckpt after that batch (step 3, where the kill test's
    last.ckpt is from step 2), then the signal's default action ends the process. The same
    command resumes from step 3 to the uninterrupted run's end, each (step, key) logged once."""
    import signal

    monkeypatch.chdir(tmp_path)
    proc, run_dir, base = _interrupted_run(object_root, tmp_path, 2, "usr2")
    assert proc.returncode == -signal.SIGUSR2, proc.stderr[-2000:]
    assert "signal received: wrote" in proc.stderr
    assert not (run_dir / "metrics.json").exists()
    assert not list((run_dir / "checkpoints").glob("*.partial"))
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == TINY_STEPS_PER_EPOCH + 1

    assert cli.main(base) == 0
    summary = json.loads((run_dir / "metrics.json").read_text())
    assert summary["resumed_from"] == "checkpoints/last.ckpt"
    assert summary["global_step"] == trained["summary"]["global_step"]
    resumed, full = _logged(_csv_rows(run_dir)), _logged(_csv_rows(trained["run_dir"]))
    assert not [k for k, n in resumed.items() if n > 1 and k[1] != "epoch"]
    assert resumed == full


def test_checkpoint_on_signal_hands_the_signal_to_the_previous_handler(object_root, tmp_path):
    """In-process, as under submitit: the handler installed before fitting (here one that
    raises, as submitit's requeue-and-exit would end the run) is called once last.ckpt is
    written, and the handlers are restored afterwards."""
    import signal

    calls = []

    class Requeued(Exception):
        pass

    def submitit_like(signum, frame):
        ckpt = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)
        calls.append((signum, ckpt["global_step"]))
        raise Requeued

    before = signal.signal(signal.SIGUSR2, submitit_like)
    try:
        cfg = _cfg(tmp_path / "run", object_root, "trainer.max_epochs=2",
                   "+callbacks.usr2._target_=scenegrasp.training.callbacks.FailAtStep",
                   "+callbacks.usr2.step=1", "+callbacks.usr2.mode=usr2")  # fmt: skip
        with pytest.raises(Requeued):
            train_shapegrasp(cfg)
        assert calls == [(signal.SIGUSR2, 2)]  # once, after the checkpoint of step 2
        assert signal.getsignal(signal.SIGUSR2) is submitit_like  # restored
    finally:
        signal.signal(signal.SIGUSR2, before)


def test_ctrl_c_mid_training_exits_130_keeping_the_last_checkpoint(object_root, tmp_path):
    """SIGINT (Ctrl-C) at the start of step 3, in a real ``scenegrasp train shapegrasp``
    process: Lightning's own shutdown runs (it would exit 1), the command exits 130 with one
    ``interrupted`` line and no traceback, and last.ckpt (step 2) is left as it was."""
    import subprocess
    import sys

    from sigint_callback import default_sigint, env_with_this_folder, sigint_overrides

    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "scenegrasp.cli", "train", "shapegrasp", "experiment=stage1_tiny",
         "trainer=cpu", f"data.root={object_root}", "scale_figure.enabled=false",
         f"hydra.run.dir={run_dir}", *sigint_overrides(TINY_STEPS_PER_EPOCH + 1)],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env_with_this_folder(),
        preexec_fn=default_sigint,
    )  # fmt: skip
    assert proc.returncode == 130, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr[-3000:]
    assert "scenegrasp: interrupted" in proc.stderr.splitlines()
    assert any("interrupted (Ctrl-C) at global step 3" in line for line in proc.stderr.splitlines())
    assert not (run_dir / "metrics.json").exists()
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == TINY_STEPS_PER_EPOCH


def test_ckpt_path_resolution(tmp_path):
    assert resolve_ckpt_path(None, tmp_path) is None
    assert resolve_ckpt_path("last", tmp_path) is None  # nothing to resume: start afresh
    (tmp_path / "last.ckpt").write_bytes(b"")
    assert resolve_ckpt_path("last", tmp_path) == tmp_path / "last.ckpt"
    with pytest.raises(ConfigError, match="no such checkpoint"):
        resolve_ckpt_path(str(tmp_path / "nope.ckpt"), tmp_path)


def test_resume_config_differences_skip_expected_keys():
    old = {"trainer": {"max_epochs": 1, "precision": "32-true"}, "paths": {"output_dir": "a"}}
    new = {"trainer": {"max_epochs": 2, "precision": "16-mixed"}, "paths": {"output_dir": "b"}}
    assert config_differences(old, new) == ["trainer.precision: '32-true' -> '16-mixed'"]


def test_missing_object_set_is_a_clean_error(tmp_path):
    with pytest.raises(ConfigError, match="scenegrasp generate objects"):
        train_shapegrasp(_cfg(tmp_path / "run", tmp_path / "missing"))


# -- W&B offline -------------------------------------------------------------------------------


def test_wandb_logger_runs_offline_into_the_run_folder(object_root, tmp_path, monkeypatch):
    for var in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(var, str(tmp_path / "wandb_home"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    run_dir = tmp_path / "run"
    summary = train_shapegrasp(
        _cfg(run_dir, object_root, "logger=wandb", "trainer.max_epochs=1", "test=false")
    )
    assert summary["global_step"] == TINY_STEPS_PER_EPOCH
    runs = list((run_dir / "wandb").glob("offline-run-*"))  # nothing synced: offline
    assert len(runs) == 1 and any(runs[0].rglob("*.wandb"))
    assert runs[0].name.endswith("-sg-" + stable_hash(str(run_dir.resolve()), 12))  # resumable id


# -- DDP ---------------------------------------------------------------------------------------


@pytest.mark.slow  # two spawned processes on the CPU (gloo): ~30 s
def test_ddp_spawn_on_two_cpu_processes(object_root, tmp_path):
    run_dir = tmp_path / "run"
    summary = train_shapegrasp(
        _cfg(run_dir, object_root, "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2")
    )
    # each process takes half of the 8 training items: one step of 4 per epoch
    assert summary["global_step"] == 2 and summary["epochs"] == 2
    assert summary["last_checkpoint"] == "checkpoints/last.ckpt" and summary["best_score"] > 0
    assert summary["test"]["test/chamfer"] > 0
    assert [r["step"] for r in _csv_rows(run_dir) if r.get("train/loss")] == ["0", "1"]


# -- every option composes ------------------------------------------------------------------


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (REPO_CONF / group).glob("*.yaml"))


def _stage1_ablations() -> list[str]:
    """The ablations whose header declares stage 1 (``# Ablation (stage 1)``), and baseline."""
    folder = REPO_CONF / "experiment" / "ablation"
    return [n for n in _options("experiment/ablation")
            if n == "baseline" or "# Ablation (stage 1)" in (folder / f"{n}.yaml").read_text()]  # fmt: skip


@pytest.mark.parametrize(
    "override",
    [f"{g}={o}" for g in ("experiment", "logger", "trainer", "debug", "callbacks")
     for o in _options(g)]
    + [f"experiment/ablation={o}" for o in _stage1_ablations()]
    + [f"hparams_search={o}" for o in _options("hparams_search") if o.startswith("stage1")]
    + [f"hydra/launcher={o}" for o in _options("hydra/launcher")],
)  # fmt: skip
def test_every_option_composes_into_valid_configs(tmp_path, override):
    cfg = compose_config("train_shapegrasp", [override], output_dir=tmp_path)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert resolved["task_name"] == "train_shapegrasp"
    ShapeGraspAEConfig(**resolved["model"]["model_config"])
    ShapeGraspLossConfig(**resolved["loss"])
    assert resolved["loss"]["max_width"] == resolved["model"]["model_config"]["max_width"]
    assert resolved["trainer"]["_target_"] == "lightning.pytorch.Trainer"
    for node in (resolved.get("logger") or {}).values():
        assert node["save_dir"] == str(tmp_path)


@pytest.mark.parametrize("logger", _options("logger"))
def test_loggers_and_callbacks_instantiate(tmp_path, logger):
    from scenegrasp.training.train import build_callbacks, build_loggers

    cfg = compose_config("train_shapegrasp", [f"logger={logger}"], output_dir=tmp_path)
    loggers = build_loggers(cfg.logger, tmp_path, None)  # no experiment is started yet
    assert loggers and all(lg.save_dir == str(tmp_path) for lg in loggers)
    wandb = [lg for lg in loggers if type(lg).__name__ == "WandbLogger"]
    assert all(lg._offline for lg in wandb)  # offline unless WANDB_MODE / offline=false say so
    names = {type(c).__name__ for c in build_callbacks(cfg.callbacks)}
    assert {"ModelCheckpoint", "LearningRateMonitor", "TQDMProgressBar"} <= names


def test_cli_lists_the_train_command(capsys):
    assert cli.main(["train", "--help"]) == 0
    assert "train shapegrasp" in capsys.readouterr().out


# -- stage-2 embedding targets from a trained checkpoint -----------------------------------------


def test_embed_objects_encodes_every_model_with_the_checkpoint(trained, object_root, tmp_path):
    from scenegrasp.data.scene_data import load_embeddings, load_embeddings_meta
    from scenegrasp.models.embed_objects import model_points
    from scenegrasp.objects.mesh_io import NocsObjModels
    from scenegrasp.tasks.embed_objects import run_embed_objects

    ckpt = trained["run_dir"] / trained["summary"]["best_checkpoint"]
    cfg = compose_config("embed_objects", [f"checkpoint={ckpt}", f"root={object_root}",
                                           f"out={tmp_path / 'emb.npz'}", "batch_size=3"],
                         output_dir=tmp_path / "run")  # fmt: skip
    table = load_embeddings(run_embed_objects(cfg))
    models = NocsObjModels(object_root / "obj_models")
    records = [r for s in models.splits() for r in models.instances(s)]
    assert set(table) == {r.model_id for r in records}
    model = load_shapegrasp_checkpoint(ckpt).model.eval()
    rec = records[-1]  # the reference: encode one model's points by hand
    points = model_points(models.load(rec).mesh, model.config.n_points, rec.model_id)
    with torch.no_grad():
        expected = model.encode(torch.from_numpy(points)[None])[0].numpy()
    assert table[rec.model_id].shape == (model.config.embedding_dim,)
    assert torch.allclose(torch.from_numpy(table[rec.model_id]), torch.from_numpy(expected),
                          atol=1e-5)  # fmt: skip
    assert load_embeddings_meta(tmp_path / "emb.npz")["n_points"] == model.config.n_points
    with pytest.raises(ConfigError, match="checkpoint"):
        run_embed_objects(compose_config("embed_objects", [f"root={object_root}"],
                                         output_dir=tmp_path / "run2"))  # fmt: skip


def test_figure_scales_from_a_checkpoint(trained, object_root, tmp_path):
    from scenegrasp.tasks.figure_scales import run_figure_scales

    ckpt = trained["run_dir"] / trained["summary"]["best_checkpoint"]
    out = tmp_path / "fig.png"
    cfg = compose_config("figure_scales", [f"checkpoint={ckpt}", f"objects_root={object_root}",
                                           "category=mug", f"out={out}", "n_scales=3"],
                         output_dir=tmp_path / "run")  # fmt: skip
    assert run_figure_scales(cfg) == out and out.stat().st_size > 1000
    with pytest.raises(ConfigError, match="no camera instance"):
        run_figure_scales(compose_config("figure_scales", [f"checkpoint={ckpt}",
                                         f"objects_root={object_root}", "category=camera"],
                                         output_dir=tmp_path / "run2"))  # fmt: skip
