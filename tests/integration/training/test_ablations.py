"""Every experiment and ablation config composes and trains for one step; the ablation script.

Experiments (``conf/experiment/*.yaml``) run on the tiny object set / scene root of the conftest
with their own model, loss and optimiser settings, for one optimizer step, one validation and
one test batch. Ablations (``conf/experiment/ablation/*.yaml``) run on top of ``stage1_tiny`` /
``stage2_tiny``; each declares its stage in its header (``# Ablation (stage N)``; the reference,
``baseline``, is both). ``experiments/ablations.py --tiny`` runs the ablation sweep itself.
"""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from scenegrasp.config import compose_config
from scenegrasp.training.train import train_shapegrasp
from scenegrasp.training.train_scene import train_scenegrasp

REPO = Path(__file__).resolve().parents[3]
EXPERIMENTS = REPO / "conf" / "experiment"
ABLATIONS = EXPERIMENTS / "ablation"
#: slow-marked: the paper-sized networks, the pipeline presets (more decoded points, val mAP);
#: the other ablations of the tiny bases are slow-marked too, except the baseline (~1 s each)
SLOW = {"stage1_cpu", "backbone_paper", "pipeline_stage1", "pipeline_stage2"}
#: need a checkpoint to start from (init_from): test_finetune_configs_start_from_a_checkpoint
FINETUNE = {"finetune_real", "finetune"}

pytestmark = pytest.mark.usefixtures("clean_run_env")


def ablation_stages(name: str) -> set[int]:
    """The stages an ablation file declares in its header (``# Ablation (stage N)``)."""
    text = (ABLATIONS / f"{name}.yaml").read_text()
    if name == "baseline":
        return {1, 2}
    found = {int(n) for n in re.findall(r"^# Ablation \(stage (\d)\)", text, flags=re.M)}
    assert found, f"{name}.yaml: no '# Ablation (stage N)' header line"
    return found


def experiment_stage(name: str) -> int:
    if "stage1" in name:
        return 1
    if "stage2" in name or "finetune" in name:
        return 2
    raise AssertionError(f"experiment {name!r}: add it to experiment_stage() (stage 1 or 2?)")


def _names(folder: Path) -> list[str]:
    return sorted(p.stem for p in folder.glob("*.yaml"))


@pytest.fixture(scope="module")
def scene_root(make_scene_root) -> Path:
    return make_scene_root("scenes", "scenes.config.intrinsics.height=128",
                           "scenes.config.intrinsics.cy=63.5")  # fmt: skip


ONE_STEP = ["trainer=cpu", "trainer.max_epochs=1", "++trainer.max_steps=1", "++trainer.max_time=null",
            "++trainer.limit_val_batches=1", "++trainer.limit_test_batches=1",
            "trainer.num_sanity_val_steps=0", "trainer.log_every_n_steps=1",
            "++callbacks.progress_bar.refresh_rate=0"]  # fmt: skip


def stage1_overrides(root: Path) -> list[str]:
    return [*ONE_STEP, f"data.root={root}", "data.n_points=128", "data.num_workers=0",
            "data.batch_size=4", "scale_figure.enabled=false"]  # fmt: skip


def stage2_overrides(root: Path) -> list[str]:
    return [*ONE_STEP, f"data.root={root}", "data.embeddings_path=null", "data.num_workers=0",
            "data.batch_size=2", "data.test_split=test"]  # fmt: skip


def _one_step(stage: int, overrides: list[str], run_dir: Path, object_root: Path,
              scene_root: Path) -> dict:  # fmt: skip
    if stage == 1:
        cfg = compose_config("train_shapegrasp", [*overrides, *stage1_overrides(object_root)],
                             output_dir=run_dir)  # fmt: skip
        return train_shapegrasp(cfg)
    cfg = compose_config("train_scenegrasp", [*overrides, *stage2_overrides(scene_root)],
                         output_dir=run_dir)  # fmt: skip
    return train_scenegrasp(cfg)


def _params() -> list:
    params = []
    for name in _names(EXPERIMENTS):
        if name not in FINETUNE:
            marks = [pytest.mark.slow] if name in SLOW else []
            params.append(pytest.param(experiment_stage(name), [f"experiment={name}"],
                                       id=f"experiment={name}", marks=marks))  # fmt: skip
    for name in _names(ABLATIONS):
        if name in FINETUNE:
            continue
        for stage in sorted(ablation_stages(name)):
            marks = [pytest.mark.slow] if name in SLOW or name != "baseline" else []
            base = "stage1_tiny" if stage == 1 else "stage2_tiny"
            params.append(pytest.param(stage, [f"experiment={base}", f"experiment/ablation={name}"],
                                       id=f"stage{stage}-ablation={name}", marks=marks))  # fmt: skip
    return params


@pytest.mark.parametrize(("stage", "overrides"), _params())
def test_every_experiment_config_trains_for_one_step(
    stage, overrides, tiny_object_set, scene_root, tmp_path
):
    summary = _one_step(stage, overrides, tmp_path / "run", tiny_object_set, scene_root)
    assert summary["global_step"] == 1
    assert summary["test"]["test/loss"] is not None and summary["test"]["test/loss"] > 0
    assert (tmp_path / "run" / "checkpoints" / "last.ckpt").is_file()


def test_the_switches_of_the_ablations_reach_the_model_and_the_loss(tiny_object_set, tmp_path):
    """no_scale_input and no_gate change the first step already (the other stage-1 ablations
    only once the gate opens): their logged losses differ from the baseline's."""
    import torch

    losses = {}
    for name in ("baseline", "no_scale_input", "no_gate"):
        run = tmp_path / name
        _one_step(1, ["experiment=stage1_tiny", f"experiment/ablation={name}"], run,
                  tiny_object_set, tmp_path)  # fmt: skip
        ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
        losses[name] = json.loads((run / "metrics.json").read_text())["test"]["test/loss"]
        first = ckpt["state_dict"]["model.decoder.hidden.0.weight"]
        assert first.shape[1] == 16 + (name != "no_scale_input"), name  # E (+ 1 scale input)
        assert ckpt["hyper_parameters"]["loss_config"]["gate"] is (name != "no_gate")
    assert losses["no_scale_input"] != losses["baseline"]
    assert losses["no_gate"] != losses["baseline"]


@pytest.mark.slow  # four stage-2 runs: ~12 s
def test_finetune_configs_start_from_a_checkpoint(tiny_object_set, scene_root, tmp_path):
    """experiment=finetune_real (its data pointed back at the tiny synthetic root) and
    experiment/ablation=finetune: weights from init_from, a new step count, the lower LR."""
    import torch

    synthetic = ["data.train_split=train", "data.val_split=val", "data.flavour=auto"]
    for base, delta in (
        ("stage2_tiny", ["experiment=stage2_tiny", "experiment/ablation=finetune"]),
        (None, ["experiment=finetune_real", *synthetic]),
    ):
        source = tmp_path / f"source_{base}"
        _one_step(2, [f"experiment={base}"] if base else [], source, tiny_object_set, scene_root)
        ckpt = source / "checkpoints" / "last.ckpt"
        run = tmp_path / f"finetune_{base}"
        summary = _one_step(2, [*delta, f"init_from={ckpt}"], run, tiny_object_set, scene_root)
        assert summary["init_from"] == str(ckpt) and summary["global_step"] == 1
        hp = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["hyper_parameters"]
        assert hp["optimizer"]["lr"] == pytest.approx(1e-4)


# -- experiments/ablations.py ----------------------------------------------------------------


def _script():
    """experiments/ablations.py as a module (it is a script, not in a package)."""
    if "scenegrasp_ablations_script" in sys.modules:
        return sys.modules["scenegrasp_ablations_script"]
    path = REPO / "experiments" / "ablations.py"
    spec = importlib.util.spec_from_file_location("scenegrasp_ablations_script", path)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_the_script_knows_every_ablation_config():
    script = _script()
    listed = set(script.STAGE1.ablations) | set(script.STAGE2.ablations) | {"finetune"}
    assert listed == set(_names(ABLATIONS))
    for name in script.STAGE1.ablations:
        assert 1 in ablation_stages(name), name
    for name in script.STAGE2.ablations:
        assert 2 in ablation_stages(name), name


def _run_script(args, tiny_object_set, scene_root, tmp_path, monkeypatch) -> tuple[int, Path]:
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "table"
    code = _script().main([
        "--tiny", f"--objects-root={tiny_object_set}", f"--scenes-root={scene_root}",
        f"--runs-dir={tmp_path / 'runs'}", f"--out={out}",
        "--set1=data.n_points=128", "--set1=model.model_config.n_points=128", *args,
    ])  # fmt: skip
    return code, out


def test_ablation_script_writes_one_table_from_the_runs(
    tiny_object_set, scene_root, tmp_path, monkeypatch
):
    code, out = _run_script(["--stage=1", "--only=baseline,no_gate"], tiny_object_set,
                            scene_root, tmp_path, monkeypatch)  # fmt: skip
    assert code == 0
    rows = json.loads((out / "ablations.json").read_text())
    assert [(r["stage"], r["ablation"], r["status"]) for r in rows] == [
        (1, "baseline", "done"), (1, "no_gate", "done")]  # fmt: skip
    runs = tmp_path / "runs" / "stage1"
    for r in rows:  # each row's numbers are its own run's metrics.json
        assert Path(r["run_dir"]) == runs / r["ablation"]
        summary = json.loads((runs / r["ablation"] / "metrics.json").read_text())
        assert r["test"] == summary["test"] and r["global_step"] == summary["global_step"] == 2
    text = (out / "ablations.md").read_text()
    assert text.count("| stage | ablation |") == 1  # one table
    chamfer = f"{rows[1]['test']['test/chamfer_cm']:.4g}"
    assert re.search(
        rf"^\| 1 \| no_gate \| `loss.gate=False` \| 1 \| 2 \| .*\| {chamfer} \|", text, re.M
    )
    # the same --runs-dir again: the finished jobs resume (nothing retrained), same table
    code, out = _run_script(["--stage=1", "--only=no_gate"], tiny_object_set, scene_root,
                            tmp_path, monkeypatch)  # fmt: skip
    assert code == 0
    again = json.loads((runs / "no_gate" / "metrics.json").read_text())
    assert again["resumed_from"] == "checkpoints/last.ckpt" and again["global_step"] == 2


def test_ablation_script_runs_each_ablation_once_per_seed_and_tables_mean_and_std(
    tiny_object_set, scene_root, tmp_path, monkeypatch
):
    code, out = _run_script(["--stage=1", "--only=baseline", "--seeds=0,1"], tiny_object_set,
                            scene_root, tmp_path, monkeypatch)  # fmt: skip
    assert code == 0
    rows = json.loads((out / "ablations.json").read_text())
    runs = tmp_path / "runs" / "stage1" / "baseline"
    assert [(r["seed"], Path(r["run_dir"])) for r in rows] == [
        (0, runs / "seed0"), (1, runs / "seed1")]  # fmt: skip
    for r in rows:  # each job ran with its own seed
        assert json.loads((Path(r["run_dir"]) / "metrics.json").read_text())["test"] == r["test"]
        assert OmegaConf.load(Path(r["run_dir"]) / "config.yaml").seed == r["seed"]
    chamfers = [r["test"]["test/chamfer_cm"] for r in rows]
    assert chamfers[0] != chamfers[1]  # other seeds, other weights
    (summary,) = json.loads((out / "ablations_summary.json").read_text())["ablations"]
    assert summary["seeds"] == [0, 1] and summary["done"] == 2
    assert summary["mean"]["test/chamfer_cm"] == pytest.approx(sum(chamfers) / 2)
    assert summary["std"]["test/chamfer_cm"] == pytest.approx(
        abs(chamfers[0] - chamfers[1]) / 2**0.5
    )
    text = (out / "ablations.md").read_text()
    cell = f"{summary['mean']['test/chamfer_cm']:.4g} ± {summary['std']['test/chamfer_cm']:.2g}"
    assert re.search(rf"^\| 1 \| baseline \| - \| 2 \(seeds 0,1\) \| 2 \| .*\| {re.escape(cell)} \|",
                     text, re.M), text  # fmt: skip


def test_summarize_gives_mean_and_sample_std_over_the_finished_runs_only():
    def row(seed, value, status="done"):
        return {"stage": 1, "ablation": "no_gate", "seed": seed, "change": "`loss.gate=False`",
                "status": status, "global_step": 10, "minutes": 1.0,
                "test": {"test/gs_ap": value} if status == "done" else {}}  # fmt: skip

    (group,) = _script().summarize([row(0, 1.0), row(1, 3.0), row(2, None, "failed or missing")])
    assert group["seeds"] == [0, 1] and (group["runs"], group["done"]) == (3, 2)
    assert group["mean"]["test/gs_ap"] == 2.0
    assert group["std"]["test/gs_ap"] == pytest.approx(2**0.5)
    (single,) = _script().summarize([row(None, 0.5)])
    assert single["mean"]["test/gs_ap"] == 0.5 and single["std"]["test/gs_ap"] is None


def test_paired_differences_subtract_the_baseline_of_the_same_seed():
    def row(name, seed, ap, status="done"):
        return {"stage": 1, "ablation": name, "seed": seed, "change": "-", "status": status,
                "global_step": 1, "minutes": 1.0, "test": {"test/gs_ap": ap}}  # fmt: skip

    rows = [row("baseline", 0, 0.30), row("baseline", 1, 0.50), row("baseline", 2, 0.40),
            row("no_gate", 0, 0.35), row("no_gate", 1, 0.45), row("no_gate", 2, None, "failed"),
            row("top_k_all", 0, 0.9)]  # fmt: skip
    (pair,) = _script().paired_differences(rows)  # top_k_all: one seed only, no pair
    assert pair["ablation"] == "no_gate" and pair["seeds"] == [0, 1]
    assert pair["mean"]["test/gs_ap"] == pytest.approx(0.0)  # +0.05 and -0.05
    assert pair["std"]["test/gs_ap"] == pytest.approx(0.1 / 2**0.5)
    text = _script().render(rows, "# t\n")
    assert "paired by seed" in text
    assert re.search(r"^\| 1 \| no_gate \| 0,1 \| \+0 ± 0\.071 \|", text, re.M), text


@pytest.mark.slow  # every ablation of both stages, the fine-tune and two re-tests: ~1 min
def test_ablation_script_full_tiny_sweep(tiny_object_set, scene_root, tmp_path, monkeypatch):
    code, out = _run_script([], tiny_object_set, scene_root, tmp_path, monkeypatch)
    assert code == 0
    rows = json.loads((out / "ablations.json").read_text())
    script = _script()
    expected = [(1, n) for n in script.STAGE1.ablations] + [(2, n) for n in script.STAGE2.ablations]
    expected += [(2, "no fine-tune (re-tested)"), (2, "fine-tuned (re-tested)")]
    assert [(r["stage"], r["ablation"]) for r in rows] == expected
    assert all(r["status"] == "done" for r in rows)
    retested = {r["ablation"]: r["test"] for r in rows if "re-tested" in r["ablation"]}
    baseline = next(r for r in rows if r["stage"] == 2 and r["ablation"] == "baseline")
    # the re-test of the baseline's best checkpoint reproduces its own test metrics
    assert retested["no fine-tune (re-tested)"]["test/loss"] == pytest.approx(
        baseline["test"]["test/loss"], rel=1e-6)  # fmt: skip
    assert retested["fine-tuned (re-tested)"]["test/loss"] != baseline["test"]["test/loss"]


def test_gate_opening_reads_the_first_open_and_half_open_steps(tmp_path):
    path = REPO / "experiments" / "gate_opening.py"
    spec = importlib.util.spec_from_file_location("scenegrasp_gate_opening_script", path)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    csv_path = tmp_path / "metrics.csv"
    csv_path.write_text("epoch,step,train/gate_fraction,val/loss\n0,0,0.0,\n0,4,,0.5\n"
                        "0,9,0.25,\n1,14,0.5,\n1,19,0.75,\n")  # fmt: skip
    assert module.gate_opening(csv_path) == {
        "first_open_step": 9, "half_open_step": 14, "last_step": 19, "last_fraction": 0.75}  # fmt: skip
    csv_path.write_text("epoch,step,val/loss\n0,4,0.5\n")
    with pytest.raises(ValueError, match="no train/gate_fraction"):
        module.gate_opening(csv_path)
