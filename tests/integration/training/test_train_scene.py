"""Stage-2 training end to end on a tiny generated scene root: run folder, loss, resume, init_from.

The scene root is made once per module by the real pipeline (the conftest's object set, then
``generate scenes`` with ``scenes=tiny`` at 160x128: the network needs H and W divisible by 32,
the preset's 160x120 is not; ~3 s). ``experiment=stage2_tiny``: a tiny network, batch 2, 4
training frames: 2 steps per epoch, seconds per run.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
import torch

from scenegrasp import cli
from scenegrasp.config import ConfigError, compose_config
from scenegrasp.models.scene_module import load_scene_weights
from scenegrasp.models.scene_net.network import SceneGraspNet, SceneGraspNetConfig
from scenegrasp.training.train_scene import train_scenegrasp

STEPS_PER_EPOCH = 2  # 2 train scenes x 2 frames, batch 2


pytestmark = pytest.mark.usefixtures("clean_run_env")


@pytest.fixture(scope="module")
def scene_root(make_scene_root) -> Path:
    return make_scene_root("scenes", "scenes.config.intrinsics.height=128",
                           "scenes.config.intrinsics.cy=63.5")  # fmt: skip


def _cfg(run_dir: Path, root: Path, *overrides: str):
    return compose_config(
        "train_scenegrasp",
        ["experiment=stage2_tiny", "trainer=cpu", f"data.root={root}", *overrides],
        output_dir=run_dir,
    )  # fmt: skip


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "csv" / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _train_losses(run_dir: Path) -> list[tuple[int, float]]:
    return [(int(r["step"]), float(r["train/loss"])) for r in _rows(run_dir) if r["train/loss"]]


@pytest.fixture(scope="module")
def trained(scene_root, tmp_path_factory) -> dict:
    run_dir = tmp_path_factory.mktemp("run_full")
    return {"run_dir": run_dir, "summary": train_scenegrasp(_cfg(run_dir, scene_root))}


def test_command_is_registered():
    rows = [c for c in cli.COMMANDS if c.words == "train scenegrasp"]
    assert rows and rows[0].task == "scenegrasp.training.train_scene:train_scenegrasp"


def test_run_writes_checkpoints_metrics_and_logs(trained):
    run_dir, summary = trained["run_dir"], trained["summary"]
    assert summary["global_step"] == 2 * STEPS_PER_EPOCH and summary["epochs"] == 2
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
    best = run_dir / summary["best_checkpoint"]
    assert best.is_file() and best.name != "last.ckpt"
    assert summary["monitor"] == "val/loss" and summary["best_score"] > 0
    assert json.loads((run_dir / "metrics.json").read_text()) == json.loads(json.dumps(summary))
    for key in ("test/loss", "test/loss_heatmap", "test/loss_pose", "test/loss_segmentation",
                "test/loss_depth", "test/loss_embedding"):  # fmt: skip
        assert key in summary["test"], key
    rows = _rows(run_dir)
    assert [s for s, _ in _train_losses(run_dir)] == list(range(2 * STEPS_PER_EPOCH))
    assert {"train/loss_heatmap", "train/pose_rotation", "train/lr", "val/loss",
            "val/loss_depth"} <= set(rows[0])  # fmt: skip
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)  # no pickles
    assert ckpt["hyper_parameters"]["net_config"]["embedding_dim"] == 16
    assert ckpt["hyper_parameters"]["scheduler"]["power"] == 0.9
    assert ckpt["scenegrasp"]["run_config"]["task_name"] == "train_scenegrasp"


def test_loss_falls_when_overfitting_one_batch(scene_root, tmp_path):
    # 80 steps: the heatmap and pose channels start at a sensible prior and the pose term
    # (weight 10) dominates, so halving the loss takes longer than the 20 steps it once took
    run_dir = tmp_path / "overfit"
    train_scenegrasp(_cfg(run_dir, scene_root, "+trainer.overfit_batches=1",
                          "trainer.max_epochs=80", "test=false"))  # fmt: skip
    losses = [v for _, v in _train_losses(run_dir)]
    assert len(losses) == 80
    assert losses[-1] < 0.5 * losses[0], losses


def test_yaw_bins_train_log_their_term_and_fit_one_batch(scene_root, tmp_path):
    run_dir = tmp_path / "yaw"
    train_scenegrasp(_cfg(run_dir, scene_root, "+trainer.overfit_batches=1",
                          "trainer.max_epochs=40", "trainer.check_val_every_n_epoch=20",
                          "test=false", "scene_net.config.yaw_bins=6"))  # fmt: skip
    rows = [r for r in _rows(run_dir) if r.get("train/loss_yaw")]
    yaw = [float(r["train/loss_yaw"]) for r in rows]
    assert len(yaw) == 40 and yaw[0] > 0.5  # about log(6) + 0.25 at the start
    assert yaw[-1] < 0.5 * yaw[0], yaw
    assert any(r.get("val/gtcell_rot_nonsym_deg") for r in _rows(run_dir))


def test_resume_continues_the_step_count(trained, scene_root, tmp_path):
    run_dir = tmp_path / "resumed"
    shutil.copytree(trained["run_dir"], run_dir)
    summary = train_scenegrasp(_cfg(run_dir, scene_root, "trainer.max_epochs=3", "test=false"))
    assert summary["resumed_from"] == "checkpoints/last.ckpt"
    assert summary["global_step"] == 3 * STEPS_PER_EPOCH and summary["epochs"] == 3
    steps = [s for s, _ in _train_losses(run_dir)]
    assert steps == list(range(3 * STEPS_PER_EPOCH))  # no gap, no duplicate


def test_resume_refuses_another_network(trained, scene_root, tmp_path):
    run_dir = tmp_path / "other"
    shutil.copytree(trained["run_dir"], run_dir)
    cfg = _cfg(run_dir, scene_root, "scene_net.config.fpn_channels=16")
    with pytest.raises(ConfigError, match=r"fpn_channels: checkpoint 8, expected 16"):
        train_scenegrasp(cfg)


def test_ctrl_c_mid_training_exits_130_keeping_the_last_checkpoint(scene_root, tmp_path):
    """SIGINT (Ctrl-C) at the start of step 3 of a real ``scenegrasp train scenegrasp``
    process: exit 130, one ``interrupted`` line, no traceback, last.ckpt (step 2) kept."""
    import subprocess
    import sys

    from sigint_callback import default_sigint, env_with_this_folder, sigint_overrides

    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "scenegrasp.cli", "train", "scenegrasp", "experiment=stage2_tiny",
         "trainer=cpu", f"data.root={scene_root}", f"hydra.run.dir={run_dir}",
         *sigint_overrides(STEPS_PER_EPOCH + 1)],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env_with_this_folder(),
        preexec_fn=default_sigint,
    )  # fmt: skip
    assert proc.returncode == 130, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr[-3000:]
    assert "scenegrasp: interrupted" in proc.stderr.splitlines()
    assert not (run_dir / "metrics.json").exists()
    ckpt = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == STEPS_PER_EPOCH


def _net_config(trained) -> SceneGraspNetConfig:
    ckpt = torch.load(trained["run_dir"] / "checkpoints" / "last.ckpt", weights_only=True)
    return SceneGraspNetConfig(**ckpt["hyper_parameters"]["net_config"])


def test_init_from_loads_weights_only(trained):
    best = trained["run_dir"] / trained["summary"]["best_checkpoint"]
    net = load_scene_weights(SceneGraspNet(_net_config(trained)), best)
    saved = torch.load(best, weights_only=True)["state_dict"]
    for name, value in net.state_dict().items():
        assert torch.equal(value, saved[f"net.{name}"]), name


def test_init_from_starts_a_new_run(trained, scene_root, tmp_path):
    best = trained["run_dir"] / trained["summary"]["best_checkpoint"]
    summary = train_scenegrasp(
        _cfg(tmp_path / "ft", scene_root, f"init_from={best}", "trainer.max_epochs=1", "test=false")
    )
    assert summary["init_from"] == str(best) and summary["resumed_from"] is None
    assert summary["global_step"] == STEPS_PER_EPOCH  # the step count starts afresh


def test_init_from_refuses_another_network_naming_tensors(trained, scene_root, tmp_path):
    best = trained["run_dir"] / trained["summary"]["best_checkpoint"]
    other = SceneGraspNetConfig(
        **{**_net_config(trained).__dict__, "stage_widths": (8, 16, 16, 32)}
    )
    with pytest.raises(ValueError, match=r"stage_widths: checkpoint \(8, 16, 16, 16\)") as err:
        load_scene_weights(SceneGraspNet(other), best)
    assert "trunk." in str(err.value) and "checkpoint (16," in str(err.value)
    cfg = _cfg(tmp_path / "bad", scene_root, f"init_from={best}",
               "scene_net.config.stage_widths=[8,16,16,32]")  # fmt: skip
    with pytest.raises(ConfigError, match=r"init_from=.*stage_widths"):
        train_scenegrasp(cfg)


def test_a_run_on_a_virtual_camera_records_it_and_the_predictor_resamples_into_it(
    scene_root, tmp_path, checkpoints
):
    """data.camera at half the focal length (96x64 about the image centre): the batches, the
    checkpoint's training camera and the predictor's network input are that camera, and a
    160x128 frame is predicted through it."""
    from scenegrasp.inference.predictor import Predictor
    from scenegrasp.nocs.io import read_frame

    camera = "data.camera={fx:72.2,fy:72.2,cx:47.5,cy:31.5,width:96,height:64}"
    summary = train_scenegrasp(
        _cfg(tmp_path / "half", scene_root, camera, "trainer.max_epochs=1", "test=false")
    )
    ckpt = tmp_path / "half" / summary["best_checkpoint"]
    saved = torch.load(ckpt, map_location="cpu", weights_only=False)["scenegrasp"]["train_camera"]
    assert saved == {"fx": pytest.approx(72.2), "fy": pytest.approx(72.2), "cx": 47.5,
                     "cy": 31.5, "width": 96.0, "height": 64.0}  # fmt: skip
    predictor = Predictor.from_checkpoint(ckpt, checkpoints["shape"], heatmap_threshold=0.0)
    frame = read_frame(checkpoints["frame"], allow_empty=True)
    assert frame.depth.shape == (128, 160)
    prepared = predictor.prepare(frame.color, frame.depth, frame.intrinsics)
    assert prepared.resampled and prepared.depth.shape == (64, 96)
    assert isinstance(predictor.predict(frame.color, frame.depth, frame.intrinsics), list)


def test_warmup_polynomial_schedule():
    from scenegrasp.models.scene_module import WarmupPolynomialLR

    opt = torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=1.0)
    sched = WarmupPolynomialLR(opt, total_steps=10, warmup_steps=2, warmup_start_factor=0.0)
    lrs = []
    for _ in range(10):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[:3] == pytest.approx([0.0, 0.5, 1.0])
    assert lrs[3] == pytest.approx((1 - 1 / 8) ** 0.9) and lrs[-1] == pytest.approx((1 / 8) ** 0.9)


@pytest.mark.slow
def test_stage2_memorises_a_few_frames(scene_root, tmp_path):
    """Catches "does not learn": trained and validated on the same 4 tiny frames, the decoded
    peaks find every object, of its class, with rotation < 5 deg and translation < 3 cm
    (median).

    The stage2_tiny network is widened (31 K -> ~90 K parameters) and trained 250 epochs: at 31 K
    and 150 epochs the symmetric median sat at 2.7-5.9 deg over seeds 0-3 (5.9 on one CPU, a
    pass on another), where this one reaches 0.7-1.2 deg (seeds 0, 1), so the test fails on a
    model that does not learn, not on float noise."""
    run_dir = tmp_path / "memorise"
    epochs = 250
    summary = train_scenegrasp(_cfg(
        run_dir, scene_root, "data.val_split=train", f"trainer.max_epochs={epochs}", "test=false",
        f"trainer.check_val_every_n_epoch={epochs}", "model.optimizer.lr=3e-3",
        "scene_net.config.cell_head_channels=16", "scene_net.config.stage_widths=[16,16,32,32]",
        "scene_net.config.fpn_channels=16",
    ))  # fmt: skip
    assert summary["global_step"] == epochs * STEPS_PER_EPOCH
    last = [r for r in _rows(run_dir) if r.get("val/det_recall")][-1]
    values = {k: float(last[f"val/{k}"]) for k in ("det_recall", "peak_t_x_cm", "peak_t_y_cm",
              "peak_t_z_cm", "peak_rot_sym_deg", "peak_rot_nonsym_deg", "det_class_recall")}  # fmt: skip
    assert values["det_recall"] == 1.0 and values["det_class_recall"] == 1.0, values
    translation = (values["peak_t_x_cm"] ** 2 + values["peak_t_y_cm"] ** 2
                   + values["peak_t_z_cm"] ** 2) ** 0.5  # fmt: skip
    assert translation < 3.0, values
    rotations = [v for k, v in values.items() if "rot" in k and v == v]  # NaN: no such object
    assert rotations and max(rotations) < 5.0, values
