"""The category x scale prior inside the stage-1 network (``grasp_prior=category_scale``).

The prior's logit is added to every grasp logit, the table travels in the state dict, and a
model with the prior refuses a decode without the objects' NOCS ids.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from scenegrasp.config import compose_config
from scenegrasp.metrics.grasp_prior import CategoryScalePrior
from scenegrasp.models.components.grasp_prior_table import CategoryScalePriorTable
from scenegrasp.models.components.pointwise_decoder import PointwiseShapeGraspDecoder
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig
from scenegrasp.models.shape_grasp_module import load_shapegrasp_checkpoint

SMALL: dict[str, Any] = {"n_points": 32, "embedding_dim": 16, "encoder_point_widths": (8,),
         "encoder_global_widths": (16,), "decoder_widths": (16,), "pointwise_width": 8}  # fmt: skip
SCALES = torch.tensor([0.11, 0.3, 0.45, 0.2, 0.25, 0.5])
CATEGORIES = torch.tensor([1, 2, 6, 3, 0, 1])  # 3 and 0 are not in the prior: its overall rate


def _prior(n_bins: int = 4) -> CategoryScalePrior:
    rng = np.random.default_rng(0)
    labels = [(c, s, (rng.random(64) < 0.12 * c).astype(np.float64))
              for c in (1, 2, 6) for s in np.linspace(0.1, 0.5, 12)]  # fmt: skip
    return CategoryScalePrior.fit(labels, n_bins=n_bins)


def _model(decoder: str = "mlp", **kw) -> ShapeGraspAE:
    torch.manual_seed(0)
    cfg = ShapeGraspAEConfig(**SMALL, decoder=decoder, grasp_prior="category_scale", **kw)
    model = ShapeGraspAE(cfg)
    model.set_grasp_prior(_prior(cfg.grasp_prior_bins))
    return model.eval()


def _zero_grasp_residual(model: ShapeGraspAE) -> None:
    """Make the decoder's own grasp logit 0 at every point."""
    dec = model.decoder
    with torch.no_grad():
        if not isinstance(dec, PointwiseShapeGraspDecoder):
            out = dec.out
            rows = torch.arange(dec.n_points) * dec.channels + 3  # channel 3 of each point
            out.weight[rows] = 0
            out.bias[rows] = 0
        else:
            dec.head.weight[3] = 0
            dec.head.bias[3] = 0
            if dec.offset is not None:
                dec.offset.weight.zero_()
                dec.offset.bias.zero_()


@pytest.mark.parametrize("decoder", ["mlp", "pointwise"])
def test_zero_residual_gives_the_priors_logit(decoder):
    model = _model(decoder)
    _zero_grasp_residual(model)
    emb = torch.randn(len(SCALES), SMALL["embedding_dim"])
    out = model.decode(emb, SCALES, category=CATEGORIES)
    expected = _prior().logit(CATEGORIES, SCALES)
    torch.testing.assert_close(out.grasp_logit, expected[:, None].expand(-1, SMALL["n_points"]))
    # forward passes the category through; the prior only shifts the logits
    pts = torch.rand(len(SCALES), 20, 3) - 0.5
    full = model(pts, SCALES, CATEGORIES)
    torch.testing.assert_close(full.grasp_logit[:, 0], expected)


def test_prior_is_added_to_the_networks_logit():
    with_prior = _model()
    torch.manual_seed(0)
    plain = ShapeGraspAE(ShapeGraspAEConfig(**SMALL)).eval()  # same seed: the same weights
    plain.load_state_dict({k: v for k, v in with_prior.state_dict().items()
                           if not k.startswith("prior_table.")})  # fmt: skip
    emb = torch.randn(len(SCALES), SMALL["embedding_dim"])
    diff = (with_prior.decode(emb, SCALES, CATEGORIES).grasp_logit
            - plain.decode(emb, SCALES).grasp_logit)  # fmt: skip
    torch.testing.assert_close(diff[:, 0], _prior().logit(CATEGORIES, SCALES))
    # a model without the prior takes a category and ignores it
    torch.testing.assert_close(plain.decode(emb, SCALES, CATEGORIES).grasp_logit,
                               plain.decode(emb, SCALES).grasp_logit)  # fmt: skip


@pytest.mark.parametrize("n_bins", [1, 2, 4])
def test_table_matches_the_prior_at_any_bin_count(n_bins):
    prior = _prior(n_bins)
    table = CategoryScalePriorTable(n_bins).load_prior(prior)
    scales = torch.linspace(0.05, 0.6, 23).repeat(7)
    cats = torch.arange(7).repeat_interleave(23)
    torch.testing.assert_close(table(cats, scales), prior.logit(cats, scales))


def test_state_dict_round_trip_carries_the_table():
    model = _model("pointwise")
    state = model.state_dict()
    assert {"prior_table.inner_edges", "prior_table.logits", "prior_table.fitted"} <= set(state)
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    fresh = ShapeGraspAE(model.config).eval()
    assert not fresh.prior_table.is_fitted()
    fresh.load_state_dict(torch.load(buf, weights_only=True), strict=True)
    assert fresh.prior_table.is_fitted()
    emb = torch.randn(len(SCALES), SMALL["embedding_dim"])
    torch.testing.assert_close(fresh.decode(emb, SCALES, CATEGORIES).grasp_logit,
                               model.decode(emb, SCALES, CATEGORIES).grasp_logit)  # fmt: skip
    # without the prior the state dict has no table (old checkpoints still load)
    plain = ShapeGraspAE(ShapeGraspAEConfig(**SMALL))
    assert not any(k.startswith("prior_table") for k in plain.state_dict())


def test_missing_category_is_refused_in_one_line():
    model = _model()
    emb = torch.randn(2, SMALL["embedding_dim"])
    with pytest.raises(ValueError, match="pass category=") as info:
        model.decode(emb, SCALES[:2])
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="pass category="):
        model(torch.rand(2, 20, 3), SCALES[:2])


@pytest.mark.parametrize(
    ("category", "message"),
    [
        (torch.tensor([1]), "shape"),
        (torch.tensor([1.0, 2.0]), "int64"),
        (torch.tensor([1, 7]), "NOCS ids 0..6"),
        ([1, 2], "torch.Tensor"),
    ],
)
def test_bad_categories_are_refused(category, message):
    with pytest.raises(ValueError, match=message):
        _model().decode(torch.randn(2, SMALL["embedding_dim"]), SCALES[:2], category=category)


def test_unfitted_table_and_bad_configs_are_refused():
    model = ShapeGraspAE(ShapeGraspAEConfig(**SMALL, grasp_prior="category_scale"))
    with pytest.raises(ValueError, match="not fitted"):
        model.decode(torch.randn(2, SMALL["embedding_dim"]), SCALES[:2], CATEGORIES[:2])
    with pytest.raises(ValueError, match="grasp_prior must be one of"):
        ShapeGraspAEConfig(grasp_prior="learned")
    with pytest.raises(ValueError, match="grasp_prior_bins"):
        ShapeGraspAEConfig(grasp_prior_bins=0)
    with pytest.raises(ValueError, match="no grasp prior"):
        ShapeGraspAE(ShapeGraspAEConfig(**SMALL)).set_grasp_prior(_prior())
    with pytest.raises(ValueError, match="bins"):
        CategoryScalePriorTable(2).load_prior(_prior(4))


@pytest.mark.usefixtures("clean_run_env")
def test_training_fits_the_table_and_the_checkpoint_carries_it(tiny_object_set, tmp_path):
    from scenegrasp.training.train import train_shapegrasp

    run_dir = tmp_path / "run"
    cfg = compose_config(
        "train_shapegrasp",
        ["experiment=stage1_tiny", "trainer=cpu", f"data.root={tiny_object_set}",
         "data.n_points=128", "model.model_config.n_points=128", "trainer.max_epochs=1",
         "scale_figure.enabled=true", "model.model_config.grasp_prior=category_scale"],
        output_dir=run_dir,
    )  # fmt: skip
    summary = train_shapegrasp(cfg)
    assert "test/gs_ap" in summary["test"]
    assert (run_dir / "scale_figure.png").stat().st_size > 0  # the figure passes the category
    module = load_shapegrasp_checkpoint(Path(run_dir) / "checkpoints" / "last.ckpt")
    table = module.model.prior_table
    assert table is not None and table.is_fitted()
    assert table.get_buffer("logits")[6].abs().sum() > 0  # mugs (NOCS 6) are in the tiny set
    out = module(torch.rand(2, 50, 3) - 0.5, torch.tensor([0.12, 0.2]), torch.tensor([4, 6]))
    assert out.grasp_logit.shape == (2, 128)


def test_the_onnx_decoder_takes_the_categories_and_matches_torch(tmp_path):
    pytest.importorskip("onnxruntime")
    from scenegrasp.inference.onnx_backend import DecoderInfo, OnnxShapeDecoder
    from scenegrasp.inference.onnx_export import decoder_inputs, export_decoder

    model = _model()
    assert decoder_inputs(model) == ("embedding", "scale", "category")
    path = export_decoder(model, tmp_path / "decoder.onnx")
    onnx = OnnxShapeDecoder(path, DecoderInfo(16, float(model.decoder.max_width)))
    assert onnx.takes_category
    embedding = torch.randn(len(SCALES), 16, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        ref = model.decode(embedding, SCALES, category=CATEGORIES)
    got = onnx.decode(embedding, SCALES, category=CATEGORIES)
    torch.testing.assert_close(got.grasp_logit, ref.grasp_logit, atol=1e-4, rtol=1e-4)
    other = onnx.decode(embedding, SCALES, category=torch.full_like(CATEGORIES, 6))
    assert not torch.allclose(other.grasp_logit, got.grasp_logit, atol=1e-3)  # the prior is in
    with pytest.raises(ValueError, match="category"):
        onnx.decode(embedding, SCALES)
