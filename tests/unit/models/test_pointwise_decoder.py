"""The point-wise (folding) decoder: layout, run-time N, batching, the shared offset, sizes."""

from __future__ import annotations

import pytest
import torch

from scenegrasp.models.components.pointwise_decoder import (
    PointwiseShapeGraspDecoder,
    count_parameters,
    fibonacci_sphere,
)
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig


@pytest.fixture(scope="module")
def decoder() -> PointwiseShapeGraspDecoder:
    torch.manual_seed(0)
    return PointwiseShapeGraspDecoder(n_points=96, width=32).eval()


def _inputs(b: int, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(b, 128, generator=gen), torch.linspace(0.1, 0.5, b)


def test_fibonacci_sphere_is_unit_nearly_uniform_and_deterministic():
    q = fibonacci_sphere(2000, torch.float64)
    assert q.shape == (2000, 3)
    torch.testing.assert_close(q.norm(dim=-1), torch.ones(2000, dtype=torch.float64))
    assert q.mean(dim=0).abs().max() < 2e-3  # balanced over the sphere
    # a uniform lattice: every point's nearest neighbour is about equally far
    d = torch.cdist(q, q) + 10 * torch.eye(2000, dtype=torch.float64)
    nearest = d.min(dim=1).values
    assert nearest.max() / nearest.min() < 1.6
    assert torch.equal(fibonacci_sphere(2000, torch.float64), q)
    with pytest.raises(ValueError, match="positive"):
        fibonacci_sphere(0)


def test_layout_and_directions(decoder):
    emb, scale = _inputs(3)
    out = decoder(emb, scale)
    assert out.points.shape == (3, 96, 3) and out.grasp_logit.shape == (3, 96)
    assert out.width_logits.shape == (3, 96, 10)
    torch.testing.assert_close(out.baseline.norm(dim=-1), torch.ones(3, 96))
    torch.testing.assert_close(out.approach.norm(dim=-1), torch.ones(3, 96))
    assert (out.baseline * out.approach).sum(-1).abs().max() < 1e-5
    raw = decoder.raw(emb, scale)
    assert raw.shape == (3, 96, decoder.channels)
    torch.testing.assert_close(raw[..., :3], out.points)
    torch.testing.assert_close(raw[..., 3], out.grasp_logit)


def test_n_points_is_a_run_time_choice(decoder):
    emb, scale = _inputs(2)
    few = decoder(emb, scale, n_points=17)
    assert few.points.shape == (2, 17, 3) and few.width_logits.shape == (2, 17, 10)
    # the default N uses the stored template; asking for it explicitly is the same decode
    torch.testing.assert_close(decoder(emb, scale, n_points=96).points, decoder(emb, scale).points)
    assert "template" not in decoder.state_dict()  # checkpoints do not fix N


def test_batch_consistent_and_scale_matters(decoder):
    emb, scale = _inputs(4, seed=2)
    batched = decoder.raw(emb, scale)
    for i in range(4):
        torch.testing.assert_close(decoder.raw(emb[i : i + 1], scale[i : i + 1])[0], batched[i],
                                   atol=1e-5, rtol=1e-5)  # fmt: skip
    assert not torch.allclose(decoder.raw(emb, scale * 2), batched)


def test_grasp_offset_is_shared_by_all_points_of_an_object():
    torch.manual_seed(3)
    dec = PointwiseShapeGraspDecoder(n_points=50, width=16).eval()
    emb, scale = _inputs(2, seed=4)
    before = dec(emb, scale).grasp_logit
    assert dec.offset is not None
    with torch.no_grad():
        dec.offset.bias += 1.5
    shift = dec(emb, scale).grasp_logit - before
    torch.testing.assert_close(shift, torch.full_like(shift, 1.5))
    assert PointwiseShapeGraspDecoder(n_points=50, width=16, grasp_offset=False).offset is None


def test_use_scale_false_ignores_the_scale():
    torch.manual_seed(5)
    dec = PointwiseShapeGraspDecoder(n_points=20, width=16, use_scale=False)
    emb, scale = _inputs(2)
    assert torch.equal(dec.raw(emb, scale), dec.raw(emb, 3 * scale))


def test_the_auto_encoder_builds_either_decoder_with_far_fewer_parameters_pointwise():
    mlp = ShapeGraspAE(ShapeGraspAEConfig(n_points=1024))
    pointwise = ShapeGraspAE(ShapeGraspAEConfig(n_points=1024, decoder="pointwise"))
    assert isinstance(pointwise.decoder, PointwiseShapeGraspDecoder)
    assert count_parameters(mlp.decoder) > 20e6 and count_parameters(pointwise.decoder) < 0.5e6
    out = pointwise(torch.rand(2, 300, 3) - 0.5, torch.tensor([0.2, 0.3]))
    assert out.points.shape == (2, 1024, 3) and out.embedding is not None
    with pytest.raises(ValueError, match="decoder must be one of"):
        ShapeGraspAEConfig(decoder="folding")


def test_gradients_reach_every_parameter(decoder):
    dec = PointwiseShapeGraspDecoder(n_points=30, width=16)
    emb, scale = _inputs(2)
    out = dec(emb, scale)
    loss = out.points.square().sum() + out.grasp_logit.sum() + out.width_logits.sum()
    loss = loss + out.baseline.sum() + out.approach.sum()
    loss.backward()
    missing = [n for n, p in dec.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing, missing
