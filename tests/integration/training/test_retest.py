"""Reproducibility: a seeded run twice, and re-testing a run folder (training/retest.py).

One tiny stage-1 run (``experiment=stage1_tiny``, 2 epochs) is re-tested into new folders: its
best checkpoint reproduces the run's own test metrics, on the val split it reproduces the best
val/chamfer that picked the checkpoint, and ``python -m scenegrasp.training.retest`` runs it
through Hydra like any command.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.training.retest import find_checkpoint, main, run_retest
from scenegrasp.training.train import train_shapegrasp

pytestmark = pytest.mark.usefixtures("clean_run_env")


def _train(root: Path, run_dir: Path) -> dict:
    cfg = compose_config(
        "train_shapegrasp",
        ["experiment=stage1_tiny", "trainer=cpu", f"data.root={root}",
         "data.n_points=128", "model.model_config.n_points=128", "scale_figure.enabled=false"],
        output_dir=run_dir,
    )  # fmt: skip
    return train_shapegrasp(cfg)


@pytest.fixture(scope="module")
def finished(tiny_object_set, tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("finished")
    _train(tiny_object_set, run_dir)
    return run_dir


def test_the_same_config_and_seed_train_to_the_same_run(finished, tiny_object_set, tmp_path):
    """Seeded weights, shuffling and per-item subsampling: a second run is the same run."""
    import torch

    again = _train(tiny_object_set, tmp_path / "again")
    original = json.loads((finished / "metrics.json").read_text())
    assert again["test"] == original["test"] and again["best_score"] == original["best_score"]
    a = torch.load(finished / "checkpoints" / "last.ckpt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "again" / "checkpoints" / "last.ckpt", weights_only=True)
    assert all(torch.equal(v, b["state_dict"][k]) for k, v in a.items())


def _retest(run_dir: Path, out: Path, *overrides: str) -> dict:
    return run_retest(compose_config("retest", [f"run_dir={run_dir}", *overrides], output_dir=out))


def test_retest_reproduces_the_runs_test_metrics(finished, tmp_path):
    original = json.loads((finished / "metrics.json").read_text())
    result = _retest(finished, tmp_path / "again")
    assert result["checkpoint"] == str(finished / original["best_checkpoint"])
    assert result["original_test"] == original["test"]
    assert result["test"].keys() == original["test"].keys()
    for key, value in original["test"].items():
        assert result["test"][key] == pytest.approx(value, rel=1e-6, abs=1e-9), key
    assert json.loads((tmp_path / "again" / "metrics.json").read_text()) == result
    assert (tmp_path / "again" / "source_config.yaml").is_file()
    assert not (finished / "lightning_logs").exists()  # nothing written into the source run


def test_retest_on_the_val_split_gives_the_best_val_score(finished, tmp_path):
    """The best checkpoint was picked by val/chamfer: re-tested on val, that is its chamfer."""
    original = json.loads((finished / "metrics.json").read_text())
    # (the stage-1 data module refuses a split named twice: no val split in this re-test)
    result = _retest(finished, tmp_path / "val",
                     "overrides=['data.test_split=val','data.val_split=null']")  # fmt: skip
    assert result["overrides"] == ["data.test_split=val", "data.val_split=null"]
    assert result["test"]["test/chamfer"] == pytest.approx(original["best_score"], rel=1e-6)
    assert result["test"]["test/chamfer"] != pytest.approx(original["test"]["test/chamfer"])


def test_retest_from_the_command_line_with_the_last_checkpoint(finished, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert (
        main([f"run_dir={finished}", "checkpoint=last", f"hydra.run.dir={tmp_path / 'cli'}"]) == 0
    )
    result = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    assert result["checkpoint"] == str(finished / "checkpoints" / "last.ckpt")
    assert result["test"]["test/chamfer"] > 0


def test_retest_errors_name_the_problem(finished, tmp_path):
    with pytest.raises(ConfigError, match=r"no config\.yaml"):
        _retest(tmp_path, tmp_path / "out")
    with pytest.raises(ConfigError, match="no such folder"):
        _retest(tmp_path / "missing", tmp_path / "out")
    with pytest.raises(ConfigError, match="no such file"):
        find_checkpoint(finished, "checkpoints/nope.ckpt")
    unfinished = tmp_path / "unfinished"
    shutil.copytree(finished, unfinished)
    (unfinished / "metrics.json").unlink()
    with pytest.raises(ConfigError, match=r"names no best checkpoint.*checkpoint=last"):
        find_checkpoint(unfinished, "best")
    with pytest.raises(ConfigError, match=r"model_config|does not fit"):
        _retest(finished, tmp_path / "other", "overrides=['model.model_config.embedding_dim=8']")
