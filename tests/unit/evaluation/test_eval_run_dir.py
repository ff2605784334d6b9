"""``scenegrasp eval run_dir=<stage-2 run>``: re-evaluate a finished run from its folder.

The reference is the long way round, written out here: the run's best checkpoint (read from its
``metrics.json`` by hand) predicts the split of the run's data root, then ``eval`` scores that
file. Both must give the same tables.
"""

from __future__ import annotations

import pytest
import yaml
from omegaconf import OmegaConf

from scenegrasp import cli
from scenegrasp.config import ConfigError, compose_config
from scenegrasp.inference.predictor import Predictor
from scenegrasp.tasks.eval import run_eval
from scenegrasp.tasks.predict import predict_split
from scenegrasp.utils.io import read_json

pytestmark = pytest.mark.usefixtures("clean_run_env")

FAST = ["shape.n_gt_points=256", "grasps.sdf_resolution=32", "max_frames=2"]


def _eval(tmp_path, *overrides):
    out = tmp_path / "eval"
    return run_eval(compose_config("eval", [*FAST, f"out_dir={out}", *overrides],
                                   output_dir=out))  # fmt: skip


def test_run_dir_predicts_the_runs_split_with_its_best_checkpoint(checkpoints, tmp_path):
    run_dir = checkpoints["run_dir"]
    out = _eval(tmp_path / "a", f"run_dir={run_dir}")
    got = read_json(out / "metrics.json")
    assert (out / "predictions" / "predictions.npz").is_file() and (out / "tables.md").is_file()

    # by hand: the best checkpoint of metrics.json, the data root of config.yaml
    best = run_dir / read_json(run_dir / "metrics.json")["best_checkpoint"]
    root = str(yaml.safe_load((run_dir / "config.yaml").read_text())["data"]["root"])
    by_hand = tmp_path / "by_hand"
    # the post-processing eval's defaults configure, as scenegrasp predict's do
    defaults = compose_config("eval", [f"out_dir={tmp_path}"], output_dir=tmp_path)
    post = {k: OmegaConf.to_container(defaults[k]) for k in ("refine", "grasp_filter")}
    predict_split(OmegaConf.create({"root": root, "split": "test", "max_frames": 2,
                                    "out_dir": str(by_hand)}),
                  Predictor.from_checkpoint(best, gs_threshold=0.0, **post))  # fmt: skip
    want = read_json(
        _eval(tmp_path / "b", f"predictions={by_hand / 'predictions.npz'}", f"root={root}")
        / "metrics.json"
    )
    assert got["root"] == root and got["split"] == "test" and got["frames"] == 2
    for key in ("pose", "shape", "grasps"):
        assert got[key] == want[key], key


def test_run_dir_of_a_stage1_run_points_at_retest(tmp_path):
    run = tmp_path / "stage1_run"
    run.mkdir()
    (run / "config.yaml").write_text("task_name: train_shapegrasp\ndata: {root: x}\n")
    with pytest.raises(ConfigError, match="scenegrasp retest run_dir="):
        _eval(tmp_path, f"run_dir={run}")


def test_run_dir_errors_name_the_problem(checkpoints, tmp_path):
    with pytest.raises(ConfigError, match=r"no config\.yaml"):
        _eval(tmp_path, f"run_dir={tmp_path / 'nothing_here'}")
    assert cli.main(["eval", f"run_dir={checkpoints['run_dir']}", "checkpoint=nope.ckpt",
                     f"out_dir={tmp_path / 'cli'}", *FAST]) != 0  # fmt: skip
