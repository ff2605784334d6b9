"""The stage-1 LightningModule on its own (the full loop is in tests/integration/training)."""

from __future__ import annotations

import functools

import pytest
import torch

from scenegrasp.models.shape_grasp_module import ShapeGraspModule

TINY = {
    "n_points": 64,
    "embedding_dim": 8,
    "encoder_point_widths": [8],
    "encoder_global_widths": [16],
    "decoder_widths": [16],
}


def test_hyperparameters_are_plain_and_rebuild_the_module():
    module = ShapeGraspModule(
        TINY,
        {"top_k": 16},
        optimizer=functools.partial(torch.optim.SGD, lr=0.1, momentum=0.9),
        scheduler={"_target_": "torch.optim.lr_scheduler.StepLR", "step_size": 2},
    )
    hp = dict(module.hparams)
    assert hp["optimizer"] == {"_target_": "torch.optim.sgd.SGD", "lr": 0.1, "momentum": 0.9}
    assert hp["model_config"]["encoder_point_widths"] == [8]  # lists, not tuples
    assert hp["loss_config"]["top_k"] == 16
    clone = ShapeGraspModule(**hp)
    assert clone.model_config == module.model_config

    conf = module.configure_optimizers()
    assert isinstance(conf["optimizer"], torch.optim.SGD)
    assert conf["lr_scheduler"]["name"] == "train/lr"
    assert conf["lr_scheduler"]["interval"] == "epoch"


def test_defaults_are_the_papers_adam_without_a_schedule():
    module = ShapeGraspModule(TINY)
    opt = module.configure_optimizers()
    assert isinstance(opt, torch.optim.Adam) and opt.defaults["lr"] == 1e-4
    assert opt.defaults["weight_decay"] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"model_config": {**TINY, "bogus": 1}}, "model config has unknown fields"),
        (
            {"model_config": TINY, "loss_config": {"theta_chamfr": 0.003}},
            r"loss config has unknown fields \['theta_chamfr'\]",
        ),
        ({"model_config": TINY, "optimizer": {"lr": 1e-3}}, "_target_"),
        ({"model_config": TINY, "scheduler_interval": "batch"}, "scheduler_interval"),
        ({"model_config": TINY, "loss_config": {"n_width_bins": 8}}, "n_width_bins"),
    ],
)
def test_bad_arguments_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ShapeGraspModule(**kwargs)
