"""Stage-1 auto-encoder: shapes, the grasp heads' maths, batching, invariances, sizes, checks."""

from __future__ import annotations

import math

import pytest
import torch

from scenegrasp.config import compose_config
from scenegrasp.models.components.shape_grasp_decoder import gram_schmidt, gram_schmidt_norms
from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig, ShapeGraspOutput
from scenegrasp.tasks.bench_decoder import run_bench_decoder
from scenegrasp.utils.bench import BenchRecord

N_SMALL = 64  # decoder points in most tests: the decoder's last layer grows with N


@pytest.fixture(scope="module")
def model() -> ShapeGraspAE:
    torch.manual_seed(0)
    return ShapeGraspAE(ShapeGraspAEConfig(n_points=N_SMALL)).eval()


def _scales(b: int) -> torch.Tensor:
    return torch.linspace(0.1, 0.5, b)


@pytest.mark.parametrize(("b", "n_in"), [(1, 1), (1, 100), (3, 17), (4, 257)])
def test_output_shapes(model, b, n_in):
    out = model(torch.rand(b, n_in, 3) - 0.5, _scales(b))
    assert isinstance(out, ShapeGraspOutput) and len(out) == b
    assert out.points.shape == (b, N_SMALL, 3)
    assert out.grasp_logit.shape == out.grasp_prob.shape == (b, N_SMALL)
    assert out.width_logits.shape == out.width_prob.shape == (b, N_SMALL, 10)
    assert out.width.shape == out.width_bin.shape == (b, N_SMALL)
    assert out.baseline.shape == out.approach.shape == (b, N_SMALL, 3)
    assert out.embedding is not None and out.embedding.shape == (b, 128)
    assert model.encode(torch.rand(b, n_in, 3)).shape == (b, 128)


def test_gram_schmidt_gives_unit_perpendicular_directions():
    gen = torch.Generator().manual_seed(1)
    z1 = torch.randn(1000, 3, generator=gen) * torch.logspace(-3, 3, 1000).unsqueeze(-1)
    z2 = torch.randn(1000, 3, generator=gen) * 50.0
    b, a = gram_schmidt(z1, z2)
    assert torch.allclose(b.norm(dim=-1), torch.ones(1000), atol=1e-5)
    assert torch.allclose(a.norm(dim=-1), torch.ones(1000), atol=1e-5)
    assert (a * b).sum(-1).abs().max() < 1e-5
    assert torch.allclose(b, z1 / z1.norm(dim=-1, keepdim=True), atol=1e-6)
    # a lies in the plane of z1 and z2, on z2's side of b
    assert torch.allclose(torch.cross(a, b, dim=-1), torch.cross(z2, b, dim=-1) / torch.cross(
        z2, b, dim=-1).norm(dim=-1, keepdim=True), atol=1e-4)  # fmt: skip
    assert ((a * z2).sum(-1) > 0).all()
    b0, a0 = gram_schmidt(torch.zeros(2, 3), torch.zeros(2, 3))  # degenerate: no NaN
    assert torch.isfinite(b0).all() and torch.isfinite(a0).all()


def test_gram_schmidt_norms_are_the_divisors_and_bound_the_direction_error():
    # analytic: z1 = (3, 0, 0) -> |z1| = 3; z2 = (1, 2, 0) -> residual (0, 2, 0), norm 2
    n1, n2 = gram_schmidt_norms(torch.tensor([[3.0, 0, 0]]), torch.tensor([[1.0, 2, 0]]))
    assert n1.tolist() == [3.0] and n2.tolist() == [2.0]
    # property: a raw perturbation d moves the approach by about d / residual norm
    gen = torch.Generator().manual_seed(2)
    z1 = torch.randn(500, 3, generator=gen, dtype=torch.float64)
    z2 = z1 + torch.randn(500, 3, generator=gen, dtype=torch.float64) * torch.logspace(
        -4, 0, 500, dtype=torch.float64).unsqueeze(-1)  # from nearly parallel to generic  # fmt: skip
    d = 1e-7
    _, a = gram_schmidt(z1, z2, eps=1e-30)
    _, a_moved = gram_schmidt(z1, z2 + d * torch.randn(500, 3, generator=gen, dtype=torch.float64),
                              eps=1e-30)  # fmt: skip
    _, residual = gram_schmidt_norms(z1, z2)
    error = (a_moved - a).norm(dim=-1)
    assert (error * residual <= 5 * d).all()  # |N(0, I3) d| < 5 d for all 500 draws
    assert (error[:50] > 100 * d).all()  # the nearly parallel ones move far more than d


def test_raw_outputs_are_the_decoded_ones_before_gram_schmidt(model):
    embedding, scale = torch.randn(3, 128), _scales(3)
    raw, out = model.decoder.raw(embedding, scale), model.decode(embedding, scale)
    assert torch.equal(raw[..., 0:3], out.points) and torch.equal(raw[..., 3], out.grasp_logit)
    b, a = gram_schmidt(raw[..., 4:7], raw[..., 7:10])
    assert torch.equal(b, out.baseline) and torch.equal(a, out.approach)


def test_decoded_directions_are_unit_and_perpendicular(model):
    out = model.decode(torch.randn(6, 128), _scales(6))
    assert torch.allclose(out.baseline.norm(dim=-1), torch.ones(6, N_SMALL), atol=1e-5)
    assert torch.allclose(out.approach.norm(dim=-1), torch.ones(6, N_SMALL), atol=1e-5)
    assert (out.baseline * out.approach).sum(-1).abs().max() < 1e-5


def test_width_softmax_is_over_the_bins_even_for_one_object(model):
    out = model.decode(torch.randn(1, 128), torch.tensor([0.2]))
    prob = out.width_prob
    assert torch.allclose(prob.sum(-1), torch.ones(1, N_SMALL), atol=1e-6)
    by_hand = out.width_logits.exp() / out.width_logits.exp().sum(-1, keepdim=True)
    assert torch.allclose(prob, by_hand, atol=1e-6)
    # the public code's softmax over dim 0 makes every probability 1 for a single object
    assert (prob < 0.99).all()
    assert not torch.allclose(prob, torch.softmax(out.width_logits, dim=0))
    centres = (torch.arange(10) + 0.5) * 0.008
    assert torch.isin(out.width, centres).all()
    assert len(torch.unique(out.width_bin)) > 1  # random init: the arg-max bin varies per point


def test_width_is_the_centre_of_the_argmax_bin():
    logits = torch.full((1, 3, 10), -5.0)
    logits[0, 0, 0] = logits[0, 1, 4] = logits[0, 2, 9] = 5.0
    z = torch.zeros(1, 3)
    v = torch.tensor([1.0, 0.0, 0.0]).expand(1, 3, 3)
    out = ShapeGraspOutput(torch.zeros(1, 3, 3), z, logits, v, v, max_width=0.08)
    assert torch.allclose(out.width, torch.tensor([[0.004, 0.036, 0.076]]))
    assert out.grasp_prob.eq(0.5).all() and out.bin_size == pytest.approx(0.008)
    moved = out.to(torch.float64).detach()
    assert moved.points.dtype == torch.float64 and moved.max_width == 0.08


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_decode_is_batch_consistent(model, dtype):
    """K objects decoded in one batch = each decoded alone (no interaction across the batch).

    In float32 the raw outputs agree to ~1e-7, but a direction normalises z2 minus its part
    along b, which amplifies that by 1 / |z2 - <b, z2> b| (up to ~1e-5 at a random init), so
    the directions are compared in float64.
    """
    model = ShapeGraspAE(model.config).to(dtype).eval()
    gen = torch.Generator().manual_seed(2)
    emb = torch.randn(5, 128, generator=gen).to(dtype)
    scale = _scales(5).to(dtype)
    names = ["points", "grasp_logit", "width_logits", "grasp_prob", "width_prob"]
    if dtype == torch.float64:
        names += ["baseline", "approach", "width"]
    batched = model.decode(emb, scale)
    for i in range(5):
        one = model.decode(emb[i : i + 1], scale[i : i + 1])
        for name in names:
            assert torch.allclose(getattr(one, name)[0], getattr(batched, name)[i], atol=1e-5), name


def test_encoder_is_permutation_invariant_and_takes_any_n(model):
    gen = torch.Generator().manual_seed(3)
    pts = torch.rand(2, 300, 3, generator=gen) - 0.5
    emb = model.encode(pts)
    perm = torch.randperm(300, generator=gen)
    assert torch.allclose(model.encode(pts[:, perm]), emb, atol=1e-5)
    # repeating points changes nothing either (max-pooling), so N_in is free
    assert torch.allclose(model.encode(torch.cat([pts, pts[:, :50]], dim=1)), emb, atol=1e-5)
    assert model.encode(pts[:, :1]).shape == (2, 128)


def test_use_scale_false_ignores_the_scale():
    torch.manual_seed(4)
    emb = torch.randn(3, 128)
    ablation = ShapeGraspAE(ShapeGraspAEConfig(n_points=N_SMALL, use_scale=False))
    a, b = ablation.decode(emb, _scales(3)), ablation.decode(emb, _scales(3) * 3)
    assert torch.equal(a.points, b.points) and torch.equal(a.width_logits, b.width_logits)
    scaled = ShapeGraspAE(ShapeGraspAEConfig(n_points=N_SMALL))
    a, b = scaled.decode(emb, _scales(3)), scaled.decode(emb, _scales(3) * 3)
    assert not torch.allclose(a.points, b.points)
    normalised = ShapeGraspAE(ShapeGraspAEConfig(n_points=N_SMALL, scale_input="normalised"))
    normalised.load_state_dict(scaled.state_dict())
    s = _scales(3)
    ref = scaled.decode(emb, s / normalised.config.scale_reference)
    assert torch.allclose(normalised.decode(emb, s).points, ref.points, atol=1e-6)


def _linear(i: int, o: int) -> int:
    return i * o + o  # weight + bias; a kernel-1 Conv1d has the same count


@pytest.mark.parametrize("use_scale", [True, False])
def test_parameter_count_matches_the_paper_sizes(use_scale):
    n, e = 2048, 128
    encoder = (
        _linear(3, 64) + _linear(64, 128)  # per-point
        + _linear(256, 256) + _linear(256, 1024)  # after concatenating the 128-d global feature
        + _linear(1024, e)
    )  # fmt: skip
    decoder = _linear(e + int(use_scale), 512) + _linear(512, 1024) + _linear(1024, n * 20)
    model = ShapeGraspAE(ShapeGraspAEConfig(use_scale=use_scale))
    assert sum(p.numel() for p in model.encoder.parameters()) == encoder == 468_736
    assert sum(p.numel() for p in model.decoder.parameters()) == decoder
    assert sum(p.numel() for p in model.parameters()) == encoder + decoder
    if use_scale:
        assert encoder + decoder == 43_044_608
    assert not any(isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for m in model.modules())


def test_dtype_and_gradients(model):
    double = ShapeGraspAE(ShapeGraspAEConfig(n_points=8)).double()
    out = double(torch.rand(2, 10, 3, dtype=torch.float64), torch.tensor([0.1, 0.2]))
    assert out.points.dtype == torch.float64
    # a float64 scale into a float32 model is cast, not refused
    assert model.decode(torch.randn(1, 128), torch.tensor([0.3], dtype=torch.float64)).points.dtype == (
        torch.float32
    )  # fmt: skip
    small = ShapeGraspAE(ShapeGraspAEConfig(n_points=8))
    out = small(torch.rand(2, 10, 3), torch.tensor([0.1, 0.2]))
    (out.points.sum() + out.grasp_logit.sum() + out.approach.sum()).backward()
    assert all(p.grad is not None for p in small.parameters())


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda m: m.encode(torch.rand(2, 10, 2)), "points must have shape"),
        (lambda m: m.encode(torch.rand(10, 3)), "points must have shape"),
        (lambda m: m.encode(torch.zeros(1, 0, 3)), "points must hold"),
        (lambda m: m.encode(torch.ones(1, 4, 3, dtype=torch.int64)), "points must be a floating"),
        (lambda m: m.encode(torch.tensor([[[0.0, math.nan, 0.0]]])), "points contains NaN"),
        (lambda m: m(torch.tensor([[[math.inf, 0.0, 0.0]]]), torch.ones(1)), "points contains"),
        (lambda m: m(torch.rand(2, 5, 3), torch.ones(3)), "scale must have shape"),
        (lambda m: m(torch.rand(2, 5, 3), 0.2), "scale must have shape"),
        (lambda m: m.decode(torch.randn(2, 127), torch.ones(2)), "embedding must have shape"),
        (lambda m: m.decode(torch.randn(2, 128), torch.ones(2, 1)), "scale must have shape"),
        (lambda m: m.decode(torch.full((1, 128), math.nan), torch.ones(1)), "embedding contains"),
        (lambda m: m.decode(torch.randn(2, 128), torch.tensor([0.1, 0.0])), "scale must be pos"),
        (lambda m: m.decode(torch.randn(1, 128), torch.tensor([-0.1])), "scale must be pos"),
        (lambda m: m.decode(torch.randn(1, 128), torch.tensor([math.inf])), "scale must be pos"),
        (lambda m: m.decode(torch.randn(1, 128), [0.2]), "scale must be a torch.Tensor"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_tensor(model, call, match):
    with pytest.raises(ValueError, match=match):
        call(model)


def test_config_checks_and_accepts_lists():
    cfg = ShapeGraspAEConfig(n_points=16, decoder_widths=[32, 64], encoder_global_widths=[8, 16])
    assert cfg.decoder_widths == (32, 64)
    model = ShapeGraspAE(cfg)
    assert model.decoder.out.in_features == 64 and model.encoder.fc.in_features == 16
    for bad in (
        {"n_points": 0},
        {"embedding_dim": 1.5},
        {"decoder_widths": []},
        {"max_width": 0.0},
        {"scale_input": "inches"},
    ):
        with pytest.raises(ValueError):
            ShapeGraspAEConfig(**bad)
    unchecked = ShapeGraspAE(ShapeGraspAEConfig(n_points=4, check_inputs=False))
    unchecked.decode(torch.randn(1, 128), torch.tensor([-1.0]))  # values not read
    with pytest.raises(ValueError, match="embedding must have shape"):
        unchecked.decode(torch.randn(1, 3), torch.tensor([1.0]))  # shapes still checked


def test_bench_decoder_task(tmp_path):
    cfg = compose_config("bench_decoder", ["ks=[1,2]", "repeats=2"], output_dir=tmp_path)
    threads = torch.get_num_threads()
    records = run_bench_decoder(cfg)
    assert torch.get_num_threads() == threads  # restored
    assert all(isinstance(r, BenchRecord) for r in records)
    by_name: dict[str, list[BenchRecord]] = {}
    for r in records:
        by_name.setdefault(r.name, []).append(r)
    assert sorted(r.settings["k"] for r in by_name["decoder/decode_ms_median"]) == [1, 2]
    for r in by_name["decoder/decode_ms_median"] + by_name["decoder/ms_per_object_median"]:
        assert r.unit == "ms" and r.value > 0
        assert r.settings["threads"] == 1 and r.settings["n_points"] == 2048
        assert r.settings["device"] == "cpu" and r.settings["repeats"] == 2
    per_k = {r.settings["k"]: r.value for r in by_name["decoder/decode_ms_median"]}
    per_obj = {r.settings["k"]: r.value for r in by_name["decoder/ms_per_object_median"]}
    assert per_obj[2] == pytest.approx(per_k[2] / 2)
    (ratio,) = by_name["decoder/ratio_k2_over_k1"]
    assert ratio.value == pytest.approx(per_k[2] / per_k[1])
    assert "decoder/ratio_k10_over_k1" not in by_name  # K=10 was not measured


def test_weight_major_output_layer_equals_linear():
    from scenegrasp.models.components.shape_grasp_decoder import _weight_major_linear

    layer = torch.nn.Linear(16, 40)
    x = torch.randn(7, 16)
    torch.testing.assert_close(_weight_major_linear(layer, x), layer(x))
    x.requires_grad_(True)
    _weight_major_linear(layer, x).sum().backward()
    torch.testing.assert_close(x.grad, layer.weight.sum(0).expand(7, 16))
