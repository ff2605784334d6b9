"""The stage-2 scheduler spec: ``total_steps`` and ``warmup_epochs`` resolved from the trainer."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from scenegrasp.models.scene_module import SceneGraspModule

TINY_NET = dict(rgb_stem_channels=8, depth_stem_channels=4, stage_widths=(8, 16, 16, 32),
                fpn_channels=16, dense_head_channels=8, cell_head_channels=8, embedding_dim=16)  # fmt: skip
SCHEDULER = {"_target_": "scenegrasp.models.scene_module.WarmupPolynomialLR",
             "total_steps": None, "warmup_epochs": 1, "power": 0.9}  # fmt: skip


@pytest.mark.parametrize(
    ("max_epochs", "max_steps_total", "batches", "want_warmup"),
    [(36, 4500, 125, 125), (3, 1400, 625, 625), (100, 1400, 125, 125), (-1, 900, 300, 300)],
)
def test_warmup_epochs_count_an_epochs_batches_even_when_max_steps_cuts_the_run(
    max_epochs, max_steps_total, batches, want_warmup
):
    module = SceneGraspModule(net_config=TINY_NET, scheduler=SCHEDULER)
    trainer = SimpleNamespace(estimated_stepping_batches=max_steps_total, max_epochs=max_epochs,
                              num_training_batches=batches, accumulate_grad_batches=1)  # fmt: skip
    module._trainer = trainer  # what Lightning attaches before configure_optimizers
    spec = module._scheduler_spec()
    assert spec is not None and spec["total_steps"] == max_steps_total
    assert spec["warmup_steps"] == min(want_warmup, max_steps_total)
    assert "warmup_epochs" not in spec
    trainer.accumulate_grad_batches = 5
    assert module._scheduler_spec()["warmup_steps"] == min(batches // 5, max_steps_total)
    trainer.num_training_batches = float("inf")  # an iterable loader: fall back to the epochs
    fallback = module._scheduler_spec()["warmup_steps"]
    assert fallback == min(round(max_steps_total / max(max_epochs, 1)), max_steps_total)
