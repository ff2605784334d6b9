"""Stage-2 scene network: output layout, input checks, FLOP counting, gradients, presets, configs."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from torch import nn

from scenegrasp.config import ConfigError, config_dir
from scenegrasp.models.scene_net import (
    OUTPUT_KEYS,
    SceneGraspNet,
    SceneGraspNetConfig,
    count_flops,
    preset_config,
    split_pose,
)
from scenegrasp.models.scene_net.flops import module_flops

H, W = 64, 96  # the smallest size worth testing: stride-32 maps of 2 x 3

# Tiny versions of both presets: same structure (block type, depth refinement, head sharing),
# a few channels each, so that a forward + backward takes milliseconds.
TINY = {
    "paper": dict(
        rgb_stem_channels=8,
        depth_refine_channels=8,
        blocks_per_stage=(1, 1, 2, 1),
        stage_widths=(16, 16, 32, 32),
        bottleneck_widths=(8, 8, 16, 16),
        fpn_channels=16,
        dense_head_channels=8,
        cell_head_channels=8,
        embedding_dim=16,
    ),
    "fast": dict(
        rgb_stem_channels=8,
        depth_stem_channels=4,
        stage_widths=(8, 16, 16, 32),
        fpn_channels=16,
        dense_head_channels=8,
        cell_head_channels=8,
        embedding_dim=16,
    ),
}


def _tiny(preset: str, **overrides) -> SceneGraspNet:
    torch.manual_seed(0)
    return SceneGraspNet(preset_config(preset, **{**TINY[preset], **overrides}))


def _inputs(b: int = 2, h: int = H, w: int = W, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    rgb = torch.rand(b, 3, h, w, generator=gen)
    depth = 0.3 + 1.2 * torch.rand(b, 1, h, w, generator=gen)
    depth[:, :, : h // 4] = 0.0  # pixels without a reading are allowed
    return rgb, depth


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rotation", ["9d", "6d"])
@pytest.mark.parametrize("preset", ["paper", "fast"])
def test_output_keys_and_shapes_of_the_presets(preset, rotation):
    torch.manual_seed(0)
    net = SceneGraspNet.from_preset(preset, rotation=rotation).eval()
    with torch.no_grad():
        out = net(*_inputs(2))
    assert tuple(out) == OUTPUT_KEYS
    r = 9 if rotation == "9d" else 6
    expected = {
        "heatmap_logits": (2, 1, H, W),
        "heatmap": (2, 1, H, W),
        "segmentation": (2, 7, H, W),
        "depth": (2, 1, H, W),
        "embedding": (2, 128, H // 8, W // 8),
        "pose": (2, r + 4, H // 8, W // 8),
    }
    assert {k: tuple(v.shape) for k, v in out.items()} == expected
    assert all(v.dtype == torch.float32 and torch.isfinite(v).all() for v in out.values())


@pytest.mark.parametrize("size", [(32, 32), (96, 160), (128, 64)])
@pytest.mark.parametrize(
    ("preset", "overrides"),
    [("paper", {}), ("fast", {}), ("fast", {"dense_head_stride": 8, "shared_heads": False})],
)
def test_maps_are_exactly_full_and_one_eighth_resolution(preset, overrides, size):
    h, w = size
    net = _tiny(preset, **overrides).eval()
    with torch.no_grad():
        out = net(*_inputs(1, h, w))
    for key in ("heatmap_logits", "heatmap", "segmentation", "depth"):
        assert out[key].shape[-2:] == (h, w), key
    for key in ("embedding", "pose"):
        assert out[key].shape[-2:] == (h // 8, w // 8), key


def test_heatmap_is_the_sigmoid_of_the_logits_in_unit_interval():
    net = _tiny("paper").eval()
    with torch.no_grad():
        out = net(*_inputs(2))
    assert torch.equal(out["heatmap"], torch.sigmoid(out["heatmap_logits"]))
    assert out["heatmap"].min() >= 0.0 and out["heatmap"].max() <= 1.0
    assert out["heatmap_logits"].std() > 0  # not a constant map


def test_depth_output_is_in_metres_via_depth_scale():
    """The depth head predicts depth / depth_scale; the net multiplies back (same weights)."""
    a = _tiny("fast", depth_scale=1.0).eval()
    b = _tiny("fast", depth_scale=2.0).eval()
    b.load_state_dict(a.state_dict())
    rgb, depth = _inputs(1)
    with torch.no_grad():
        out_a, out_b = a(rgb, depth), b(rgb, 2.0 * depth)
    torch.testing.assert_close(out_b["depth"], 2.0 * out_a["depth"])
    torch.testing.assert_close(out_b["pose"], out_a["pose"])


def test_eval_mode_is_deterministic_and_per_image():
    net = _tiny("paper").eval()
    rgb, depth = _inputs(3)
    with torch.no_grad():
        first, second = net(rgb, depth), net(rgb, depth)
        alone = net(rgb[1:2], depth[1:2])
    for key in OUTPUT_KEYS:
        assert torch.equal(first[key], second[key]), key
        torch.testing.assert_close(alone[key], first[key][1:2], atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize(
    ("preset", "overrides"),
    [
        ("paper", {}),
        ("fast", {}),
        ("fast", {"separable": True, "dense_head_stride": 8}),
        ("paper", {"block": "basic", "shared_heads": True, "rotation": "6d"}),
    ],
)
def test_gradient_reaches_every_parameter(preset, overrides):
    net = _tiny(preset, **overrides).train()
    out = net(*_inputs(2))
    sum(v.sum() for v in out.values()).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing, f"no gradient for {missing}"
    assert all(torch.isfinite(p.grad).all() for p in net.parameters())


def test_inputs_are_cast_and_the_model_moves_with_to():
    net = _tiny("fast").eval()
    rgb, depth = _inputs(1)
    with torch.no_grad():
        ref = net(rgb, depth)
        cast = net(rgb.double(), depth.double())  # float64 inputs into a float32 model
        net64 = net.to(torch.float64)
        assert net64.rgb_mean.dtype == torch.float64  # the normalisation buffers move too
        out64 = net64(rgb.double(), depth.double())
    for key in OUTPUT_KEYS:
        assert cast[key].dtype == torch.float32
        torch.testing.assert_close(cast[key], ref[key])
        torch.testing.assert_close(out64[key].float(), ref[key], atol=1e-4, rtol=1e-4)


def test_exports_to_a_static_graph_with_the_same_outputs():
    """torch.export (what the ONNX exporter builds on) captures the forward, checks skipped."""
    net = _tiny("paper").eval()
    rgb, depth = _inputs(1)
    exported = torch.export.export(net, (rgb, depth), strict=False).module()
    with torch.no_grad():
        ref, got = net(rgb, depth), exported(rgb, depth)
    for key in OUTPUT_KEYS:
        torch.testing.assert_close(got[key], ref[key])


def test_fused_copy_gives_the_same_outputs_without_batchnorm_after_convs():
    net = _tiny("paper")
    net.train()
    with torch.no_grad():  # a few batches so the running statistics are not the identity
        for seed in range(3):
            net(*_inputs(2, seed=seed))
    net.eval()
    fused = net.fused()
    assert net.training is False and any(isinstance(m, nn.BatchNorm2d) for m in net.modules())
    for m in fused.modules():
        if isinstance(m, nn.Sequential):
            kinds = [type(c) for c in m]
            assert not any(a is nn.Conv2d and b is nn.BatchNorm2d for a, b in pairwise(kinds))
    rgb, depth = _inputs(2, seed=7)
    with torch.no_grad():
        ref, got = net(rgb, depth), fused(rgb, depth)
    for key in OUTPUT_KEYS:
        torch.testing.assert_close(got[key], ref[key], atol=1e-4, rtol=1e-4)


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------


def _bad_inputs(case: str) -> tuple[torch.Tensor, torch.Tensor]:
    rgb, depth = _inputs(2)
    if case == "size":
        return rgb[..., :90], depth[..., :90]
    if case == "rgb_channels":
        return torch.rand(2, 4, H, W), depth
    if case == "depth_channels":
        return rgb, depth.expand(2, 3, H, W)
    if case == "batch":
        return rgb, depth[:1]
    if case == "rgb_3d":
        return rgb[0], depth[0]
    if case == "uint8":
        return (rgb * 255).to(torch.uint8), depth
    if case == "rgb_nan":
        rgb[1, 2, 5, 7] = float("nan")
    elif case == "depth_nan":
        depth[0, 0, 3, 3] = float("nan")
    elif case == "depth_inf":
        depth[0, 0, 3, 3] = float("inf")
    elif case == "rgb_range":
        rgb = rgb * 255.0
    elif case == "depth_negative":
        depth[0, 0, 0, 0] = -0.1
    return rgb, depth


@pytest.mark.parametrize(
    ("case", "words"),
    [
        ("size", ["64 x 90", "multiples of 32"]),
        ("rgb_channels", ["rgb", "(B, 3, H, W)", "(2, 4, 64, 96)"]),
        ("depth_channels", ["depth", "(B, 1, H, W)", "(2, 3, 64, 96)"]),
        ("batch", ["depth", "(2, 1, 64, 96)", "matching rgb"]),
        ("rgb_3d", ["rgb", "(3, 64, 96)"]),
        ("uint8", ["rgb", "floating-point", "uint8", "/ 255"]),
        ("rgb_nan", ["rgb", "NaN"]),
        ("depth_nan", ["depth", "NaN", "0 for pixels without a reading"]),
        ("depth_inf", ["depth", "inf"]),
        ("rgb_range", ["rgb", "[0, 1]"]),
        ("depth_negative", ["depth", ">= 0"]),
    ],
)
def test_bad_inputs_raise_value_errors_naming_the_problem(case, words):
    net = _tiny("fast").eval()
    with pytest.raises(ValueError) as info:
        net(*_bad_inputs(case))
    for word in words:
        assert word in str(info.value), (word, str(info.value))


def test_value_checks_can_be_disabled_but_shape_checks_cannot():
    net = _tiny("fast", check_inputs=False).eval()
    with torch.no_grad():
        out = net(*_bad_inputs("rgb_range"))  # values are not read
    assert out["heatmap"].shape == (2, 1, H, W)
    with pytest.raises(ValueError, match="multiples of 32"):
        net(*_bad_inputs("size"))


# --------------------------------------------------------------------------------------------
# FLOPs
# --------------------------------------------------------------------------------------------


def test_flops_of_a_hand_made_conv_linear_and_transposed_conv():
    conv = nn.Conv2d(3, 8, kernel_size=3, stride=2, padding=1)
    assert count_flops(conv, torch.rand(2, 3, 32, 48)).total == 2 * 3 * 8 * 3 * 3 * 16 * 24 * 2
    depthwise = nn.Conv2d(8, 16, kernel_size=5, padding=2, groups=8)
    assert count_flops(depthwise, torch.rand(1, 8, 10, 10)).total == 2 * 1 * 16 * 25 * 100
    linear = nn.Linear(10, 7)
    assert count_flops(linear, torch.rand(4, 5, 10)).total == 2 * 10 * 7 * 20
    up = nn.ConvTranspose2d(4, 6, kernel_size=2, stride=2)
    assert count_flops(up, torch.rand(1, 4, 5, 5)).total == 2 * 4 * 6 * 4 * 25
    assert module_flops(nn.ReLU(), (torch.rand(3),), torch.rand(3)) == 0


def test_flops_count_every_call_and_group_by_module_name():
    class Twice(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv = nn.Conv2d(4, 4, 1)
            self.head = nn.Sequential(nn.Flatten(), nn.Linear(4 * 6 * 6, 3))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.head(self.conv(self.conv(x)))

    count = count_flops(Twice(), torch.rand(1, 4, 6, 6))
    conv, linear = 2 * 4 * 4 * 36, 2 * 144 * 3
    assert count.by_module == {"conv": 2 * conv, "head.1": linear}
    assert count.by_prefix(1) == {"conv": 2 * conv, "head": linear}
    assert count.total == 2 * conv + linear


def test_flops_of_the_presets_at_640x480():
    rgb, depth = torch.rand(1, 3, 480, 640), torch.rand(1, 1, 480, 640)
    paper = count_flops(SceneGraspNet.from_preset("paper").eval(), rgb, depth)
    fast = count_flops(SceneGraspNet.from_preset("fast").eval(), rgb, depth)
    # The published network costs about 15.5 GFLOP at 640x480; ours: 15.55.
    assert paper.total / 1e9 == pytest.approx(15.55, abs=0.05)
    groups = paper.by_prefix(1)
    assert set(groups) == {"rgb_stem", "depth_stem", "trunk", "fpn", "dense_heads", "cell_heads"}
    assert sum(groups.values()) == paper.total
    assert fast.total / 1e9 < 2.5
    assert not math.isclose(paper.total, fast.total)


# --------------------------------------------------------------------------------------------
# Presets, configs, pose layout
# --------------------------------------------------------------------------------------------


def test_paper_preset_is_the_published_layout():
    cfg = SceneGraspNetConfig.paper()
    assert cfg == SceneGraspNetConfig()
    assert (cfg.block, cfg.blocks_per_stage, cfg.stage_widths) == (
        "bottleneck",
        (3, 4, 6, 3),
        (64, 128, 256, 512),
    )
    net = SceneGraspNet(cfg)
    assert len(net.dense_heads.merges) == 3 and len(net.cell_heads.merges) == 2  # one per output
    assert net.fpn.strides == (4, 8, 16, 32)
    fast = SceneGraspNet.from_preset("fast")
    assert len(fast.dense_heads.merges) == 1 and len(fast.cell_heads.merges) == 1


@pytest.mark.parametrize("preset", ["paper", "fast"])
def test_hydra_config_of_each_preset_composes_and_instantiates(preset):
    cfg = OmegaConf.load(config_dir() / "scene_net" / f"{preset}.yaml")
    net = instantiate(cfg)
    assert isinstance(net, SceneGraspNet)
    assert net.config == preset_config(preset)  # the YAML and the classmethod agree
    with torch.no_grad():
        out = net.eval()(*_inputs(1, 32, 64))
    assert out["pose"].shape == (1, 13, 4, 8)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"block": "dense"}, "block"),
        ({"rotation": "quat"}, "rotation"),
        ({"blocks_per_stage": (2, 2, 2)}, "blocks_per_stage"),
        ({"stage_widths": (64, 0, 256, 512)}, "stage_widths"),
        ({"fpn_channels": 0}, "fpn_channels"),
        ({"dense_head_stride": 2}, "dense_head_stride"),
        ({"depth_scale": 0.0}, "depth_scale"),
        ({"rgb_std": (0.2, 0.2)}, "rgb_std"),
    ],
)
def test_config_refuses_bad_values(overrides, match):
    with pytest.raises(ValueError, match=match):
        SceneGraspNetConfig(**overrides)


def test_config_from_a_mapping_refuses_unknown_fields_and_presets_by_name():
    net = SceneGraspNet({**TINY["fast"], "stage_widths": [8, 16, 16, 32]})  # lists accepted
    assert net.config.stage_widths == (8, 16, 16, 32)
    with pytest.raises(ConfigError, match="fpn_chanels"):
        SceneGraspNet({"fpn_chanels": 32})
    with pytest.raises(ValueError, match="preset"):
        preset_config("huge")


@pytest.mark.parametrize("rotation", ["9d", "6d"])
def test_split_pose_reads_the_channel_layout(rotation):
    r = 9 if rotation == "9d" else 6
    pose = torch.randn(5, 4, r + 4)
    parts = split_pose(pose, rotation)
    assert parts.rotation.shape == (5, 4, 3, 3)
    torch.testing.assert_close(torch.linalg.det(parts.rotation), torch.ones(5, 4))
    assert torch.equal(parts.translation, pose[..., r : r + 3])
    assert torch.equal(parts.scale, pose[..., r + 3])
    with pytest.raises(ValueError, match=f"{r + 4}"):
        split_pose(torch.randn(5, r + 3), rotation)


# --------------------------------------------------------------------------------------------
# The embedding's origin
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["paper", "fast"])
def test_a_fresh_network_predicts_the_fitted_mean_embedding(preset):
    net = _tiny(preset, embedding_start="mean")  # train mode: the first step's batch statistics
    assert not net.embedding_mean_fitted
    codes = 0.05 * torch.randn(40, 16, generator=torch.Generator().manual_seed(1)) + 0.2
    net.fit_embedding_mean(codes)
    assert net.embedding_mean_fitted and int(net.embedding_mean_count) == 40
    with torch.no_grad():
        embedding = net(*_inputs())["embedding"]
    # every cell starts at the mean code, with a residual far below the codes' own spread
    residual = embedding - codes.mean(0).view(1, -1, 1, 1)
    assert residual.abs().mean() < 0.2 * codes.std(0).mean()
    assert residual.abs().max() < codes.std(0).mean()
    with pytest.raises(ValueError, match=r"\(N, 16\)"):
        net.fit_embedding_mean(torch.zeros(3, 8))
    with pytest.raises(ValueError, match="N > 0"):
        net.fit_embedding_mean(torch.zeros(0, 16))


def test_the_public_embedding_start_is_he_normal_and_refuses_unknown_starts():
    mean, public = _tiny("fast", embedding_start="mean"), _tiny("fast", embedding_start="random")
    rows = slice(0, 16)
    w_mean = mean.cell_heads.merges[0].predictor.weight[rows]
    w_public = public.cell_heads.merges[0].predictor.weight[rows]
    assert w_mean.abs().max() < 0.01 < w_public.std()
    with pytest.raises(ValueError, match="embedding_start"):
        _tiny("fast", embedding_start="zero")


def test_a_checkpoint_without_the_embedding_mean_loads_as_it_computed():
    net = _tiny("fast", embedding_start="mean").eval()
    old = {k: v for k, v in net.state_dict().items() if not k.startswith("embedding_mean")}
    reloaded = _tiny("fast", embedding_start="mean")
    reloaded.fit_embedding_mean(torch.ones(4, 16))  # whatever it held is replaced
    reloaded.load_state_dict(old, strict=True)
    reloaded.eval()
    assert reloaded.embedding_mean_fitted  # an old network is not refitted when fine-tuned
    assert torch.equal(reloaded.embedding_mean, torch.zeros(16))
    with torch.no_grad():
        a, b = net(*_inputs())["embedding"], reloaded(*_inputs())["embedding"]
    assert torch.allclose(a, b)


@pytest.mark.parametrize("shared_heads", [True, False])
def test_a_cell_class_head_adds_stride_8_logits_and_leaves_the_other_starts(shared_heads):
    net = _tiny("fast", class_head="cell", shared_heads=shared_heads).eval()
    plain = _tiny("fast", shared_heads=shared_heads).eval()
    with torch.no_grad():
        out, base = net(*_inputs(2)), plain(*_inputs(2))
    assert tuple(out) == (*OUTPUT_KEYS, "cell_class") and "cell_class" not in base
    assert out["cell_class"].shape == (2, 7, H // 8, W // 8)
    assert out["cell_class"].std() > 0  # a real head, not a constant
    # the anchored pose still starts at the identity rotation, the embedding at the mean code
    identity = torch.eye(3).reshape(9, 1, 1)
    assert (out["pose"][:, :9] - identity).abs().max() < 1e-2
    weights = torch.cat([m.predictor.weight for m in net.cell_heads.merges])  # (16 + 7 + 13, ...)
    assert weights[:16].abs().max() < 0.01 < weights[16:23].std()
    assert weights[23:].abs().max() < 1e-3
    for key in OUTPUT_KEYS:
        assert out[key].shape == base[key].shape, key
    train = _tiny("fast", class_head="cell", shared_heads=shared_heads).train()
    train(*_inputs(2))["cell_class"].sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in train.cell_heads.parameters())
    with pytest.raises(ValueError, match="class_head"):
        SceneGraspNetConfig(class_head="pixel")


@pytest.mark.parametrize("class_head", ["segmentation", "cell"])
@pytest.mark.parametrize("shared_heads", [True, False])
def test_yaw_bins_add_a_stride_8_output_that_starts_uniform(shared_heads, class_head):
    net = _tiny("fast", yaw_bins=6, shared_heads=shared_heads, class_head=class_head).eval()
    plain = _tiny("fast", shared_heads=shared_heads, class_head=class_head).eval()
    with torch.no_grad():
        out, base = net(*_inputs(2)), plain(*_inputs(2))
    extra = ("cell_class",) if class_head == "cell" else ()
    assert tuple(out) == (*OUTPUT_KEYS, *extra, "yaw") and "yaw" not in base
    assert out["yaw"].shape == (2, 12, H // 8, W // 8)
    # near-uniform bins, near-zero residuals: the yaw rows of the predictors start near zero
    weights = torch.cat([m.predictor.weight for m in net.cell_heads.merges])
    biases = torch.cat([m.predictor.bias for m in net.cell_heads.merges])
    rows = slice(len(biases) - 13 - 12, len(biases) - 13)  # 12 yaw rows, then the 13 pose rows
    assert weights[rows].abs().max() < 1e-3 and torch.all(biases[rows] == 0)
    assert out["yaw"].abs().max() < 0.1
    identity = torch.eye(3).reshape(9, 1, 1)
    assert (out["pose"][:, :9] - identity).abs().max() < 1e-2  # the pose start is unchanged
    for key in (*OUTPUT_KEYS, *extra):
        assert out[key].shape == base[key].shape, key
    train = _tiny("fast", yaw_bins=6, shared_heads=shared_heads, class_head=class_head).train()
    train(*_inputs(2))["yaw"].sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in train.cell_heads.parameters())
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="yaw_bins"):
            SceneGraspNetConfig(yaw_bins=bad)


@pytest.mark.parametrize("class_head", ["segmentation", "cell"])
def test_a_class_mean_origin_weights_each_classes_mean_code_by_the_cells_class_belief(class_head):
    net = _tiny("fast", embedding_start="class_mean", class_head=class_head).eval()
    gen = torch.Generator().manual_seed(2)
    codes = torch.randn(30, 16, generator=gen)
    classes = torch.tensor([1, 2, 2, 5] * 7 + [1, 1])  # classes 3, 4 and 6 have no codes
    net.fit_embedding_mean(codes, classes)
    means = net.embedding_class_mean
    for c in range(7):
        want = codes[classes == c].mean(0) if (classes == c).any() else codes.mean(0)
        torch.testing.assert_close(means[c], want)
    with torch.no_grad():
        out = net(*_inputs(1))
    # the residual: the same weights in a network whose origin is zero
    plain = _tiny("fast", embedding_start="mean", class_head=class_head).eval()
    state = {k: v for k, v in net.state_dict().items() if k != "embedding_class_mean"}
    plain.load_state_dict(state)
    plain.embedding_mean.zero_()
    with torch.no_grad():
        residual = plain(*_inputs(1))["embedding"]
    logits = out["cell_class"] if class_head == "cell" else None
    for i in range(H // 8):  # slow loop: each cell's object-class softmax times the class means
        for j in range(W // 8):
            if logits is None:
                cell = out["segmentation"][0, :, 8 * i : 8 * i + 8, 8 * j : 8 * j + 8].mean((1, 2))
            else:
                cell = logits[0, :, i, j]
            p = torch.softmax(cell[1:], dim=0)
            want = residual[0, :, i, j] + (p[:, None] * means[1:]).sum(0)
            torch.testing.assert_close(out["embedding"][0, :, i, j], want, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="class ids"):
        net.fit_embedding_mean(codes)


def test_the_class_mean_origin_passes_no_gradient_to_the_class_logits():
    net = _tiny("fast", embedding_start="class_mean").train()
    net.fit_embedding_mean(torch.randn(8, 16), torch.arange(8) % 6 + 1)
    net(*_inputs(1))["embedding"].sum().backward()
    grads = [p.grad for p in net.dense_heads.parameters()]  # the segmentation is read, not trained
    assert all(g is None or torch.count_nonzero(g) == 0 for g in grads)
    assert net.cell_heads.merges[0].predictor.weight.grad.abs().sum() > 0
