"""Fixtures of the inference tests: tiny trained checkpoints, shared by the session."""

from __future__ import annotations

from pathlib import Path

import pytest

from scenegrasp.config import compose_config
from scenegrasp.training.train import train_shapegrasp
from scenegrasp.training.train_scene import train_scenegrasp


@pytest.fixture(scope="session")
def checkpoints(tmp_path_factory, tiny_object_set, make_scene_root) -> dict:
    """Tiny trained checkpoints: stage1_tiny (N = 128) on the tiny object set, then
    stage2_tiny (1 epoch) on a 160x128 scene root. ``{"scene", "shape", "frame"}``: the two
    checkpoints and a frame prefix of that root. Read-only."""
    tmp = tmp_path_factory.mktemp("tiny_checkpoints")
    s1 = tmp / "stage1"
    summary1 = train_shapegrasp(compose_config(
        "train_shapegrasp",
        ["experiment=stage1_tiny", "trainer=cpu", f"data.root={tiny_object_set}",
         "scale_figure.enabled=false", "data.n_points=128", "model.model_config.n_points=128",
         "trainer.max_epochs=1"],
        output_dir=s1,
    ))  # fmt: skip
    shape_ckpt = s1 / summary1["best_checkpoint"]
    root = make_scene_root("predictor_scenes", "scenes.config.intrinsics.height=128",
                           "scenes.config.intrinsics.cy=63.5")  # fmt: skip
    s2 = tmp / "stage2"
    summary2 = train_scenegrasp(compose_config(
        "train_scenegrasp",
        ["experiment=stage2_tiny", "trainer=cpu", f"data.root={root}", "trainer.max_epochs=1",
         "test=false", f"model.shape_checkpoint={shape_ckpt}"],
        output_dir=s2,
    ))  # fmt: skip
    prefix = sorted(Path(root).glob("*/*/*_color.png"))[0]
    return {
        "scene": s2 / summary2["best_checkpoint"],
        "shape": shape_ckpt,
        "frame": Path(str(prefix)[: -len("_color.png")]),
    }
