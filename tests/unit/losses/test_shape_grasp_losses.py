"""Stage-1 losses: Chamfer, label transfer, the gate, top-k BCE, width CE, 6-DoF keypoints."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import Tensor

from scenegrasp.geometry.grasp_torch import (
    grasp_keypoints,
    grasp_pose,
    gripper_control_points,
    symmetric_control_points,
)
from scenegrasp.gripper import PandaGripper, transform_points
from scenegrasp.gripper import grasp_pose as np_grasp_pose
from scenegrasp.losses.chamfer import (
    chamfer_distance,
    nearest_neighbours,
    radius_nearest_neighbours,
)
from scenegrasp.losses.shape_grasp import (
    ShapeGraspLoss,
    ShapeGraspLossConfig,
    grasp_keypoint_distance,
    masked_topk_mean,
    shape_grasp_loss,
)
from scenegrasp.models.components.shape_grasp_decoder import ShapeGraspOutput

G = PandaGripper()


# the decoder's own output type (its first five fields are what losses and metrics read)
Out = ShapeGraspOutput


def _unit(v: Tensor) -> Tensor:
    return v / v.norm(dim=-1, keepdim=True)


def _perp_unit(a: Tensor, b: Tensor) -> Tensor:
    return _unit(a - (a * b).sum(-1, keepdim=True) * b)


def make_batch(b=2, m=48, seed=0, scale=0.3, dtype=torch.float64) -> dict[str, Tensor]:
    g = torch.Generator().manual_seed(seed)
    pts = torch.rand(b, m, 3, generator=g, dtype=dtype) - 0.5
    base = _unit(torch.randn(b, m, 3, generator=g, dtype=dtype))
    appr = _perp_unit(torch.randn(b, m, 3, generator=g, dtype=dtype), base)
    success = (torch.rand(b, m, generator=g) < 0.5).to(dtype)
    width = 0.005 + 0.065 * torch.rand(b, m, generator=g, dtype=dtype)
    wbin = torch.floor(width / G.bin_size).long()
    wbin[success == 0] = -1
    return {
        "points": pts.clone(),
        "scale": torch.full((b,), scale, dtype=dtype),
        "category": torch.arange(1, b + 1),
        "gt_points": pts,
        "gt_success": success,
        "gt_approach": appr * success[..., None],
        "gt_baseline": base,
        "gt_width": width,
        "gt_width_bin": wbin,
    }


class Leaves:
    """Prediction built from leaf tensors, as the decoder does (z1, z2 -> b, a)."""

    def __init__(self, points: Tensor, seed: int = 1, n_bins: int = 10) -> None:
        g = torch.Generator().manual_seed(seed)
        b, n, _ = points.shape
        kw = dict(generator=g, dtype=points.dtype)
        self.points = points.clone().requires_grad_(True)
        self.logit = torch.randn(b, n, **kw).requires_grad_(True)
        self.width_logits = torch.randn(b, n, n_bins, **kw).requires_grad_(True)
        self.z1 = torch.randn(b, n, 3, **kw).requires_grad_(True)
        self.z2 = torch.randn(b, n, 3, **kw).requires_grad_(True)

    def out(self) -> Out:
        base = _unit(self.z1)
        return Out(self.points, self.logit, self.width_logits, base, _perp_unit(self.z2, base))

    def grasp_grads(self) -> list[Tensor]:
        return [
            torch.zeros_like(t) if t.grad is None else t.grad
            for t in (self.logit, self.width_logits, self.z1, self.z2)
        ]


# ---------------------------------------------------------------------------------- chamfer


def _loop_nn(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.empty(len(x))
    idx = np.empty(len(x), dtype=np.int64)
    for i, p in enumerate(x):
        dd = [float(np.sum((p - q) ** 2)) for q in y]
        idx[i] = int(np.argmin(dd))
        d[i] = dd[idx[i]]
    return d, idx


def test_chamfer_matches_loop_reference():
    g = torch.Generator().manual_seed(3)
    x = torch.randn(2, 37, 3, generator=g, dtype=torch.float64)
    y = torch.randn(2, 53, 3, generator=g, dtype=torch.float64)
    cd = chamfer_distance(x, y)
    d2, idx = nearest_neighbours(x, y)
    for b in range(2):
        dxy, ixy = _loop_nn(x[b].numpy(), y[b].numpy())
        dyx, _ = _loop_nn(y[b].numpy(), x[b].numpy())
        np.testing.assert_allclose(cd[b].item(), dxy.mean() + dyx.mean(), rtol=1e-12)
        np.testing.assert_array_equal(idx[b].numpy(), ixy)
        np.testing.assert_allclose(d2[b].numpy(), dxy, rtol=1e-12)
    assert chamfer_distance(x, y, reduction="mean").item() == pytest.approx(cd.mean().item())


def test_chamfer_of_identical_and_permuted_clouds_is_exactly_zero():
    x = torch.rand(2, 64, 3)
    assert torch.equal(chamfer_distance(x, x), torch.zeros(2))
    assert torch.equal(chamfer_distance(x, x[:, torch.randperm(64)]), torch.zeros(2))


def test_chamfer_of_shifted_far_apart_points_is_two_d_squared():
    # Points 1 apart, shifted by d = 0.1 along x: each point's nearest neighbour is its partner.
    axis = torch.arange(3, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(1, -1, 3)
    d = 0.1
    cd = chamfer_distance(grid, grid + torch.tensor([d, 0.0, 0.0], dtype=torch.float64))
    assert cd.item() == pytest.approx(2 * d * d, rel=1e-12)
    # In general it is at most 2 d^2 (the partner is one candidate of the minimum).
    x = torch.rand(1, 200, 3, dtype=torch.float64)
    assert chamfer_distance(x, x + torch.tensor([d, 0, 0])).item() <= 2 * d * d + 1e-12


def test_chamfer_gradient_equals_dense_formulation():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 20, 3, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.randn(2, 30, 3, generator=g, dtype=torch.float64, requires_grad=True)
    gx, gy = torch.autograd.grad(chamfer_distance(x, y).sum(), (x, y))
    d2 = (x[:, :, None] - y[:, None]).square().sum(-1)
    dense = d2.min(2).values.mean(1) + d2.min(1).values.mean(1)
    rx, ry = torch.autograd.grad(dense.sum(), (x, y))
    torch.testing.assert_close(gx, rx)
    torch.testing.assert_close(gy, ry)


def test_neighbour_search_runs_in_float32_for_half_precision_inputs():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(1, 300, 3, generator=g).bfloat16()
    y = torch.rand(1, 300, 3, generator=g).bfloat16()
    _, idx = nearest_neighbours(x, y)
    _, ref = nearest_neighbours(x.float(), y.float())
    assert torch.equal(idx, ref)


def test_chamfer_rejects_bad_shapes():
    with pytest.raises(ValueError, match="x must have shape"):
        chamfer_distance(torch.zeros(2, 5, 2), torch.zeros(2, 5, 3))
    with pytest.raises(ValueError, match="batch size"):
        chamfer_distance(torch.zeros(2, 5, 3), torch.zeros(3, 5, 3))
    with pytest.raises(ValueError, match="reduction"):
        chamfer_distance(torch.zeros(1, 5, 3), torch.zeros(1, 5, 3), reduction="sum")


def test_label_transfer_respects_radius_like_a_loop():
    g = torch.Generator().manual_seed(5)
    x = torch.rand(2, 40, 3, generator=g, dtype=torch.float64)
    y = torch.rand(2, 25, 3, generator=g, dtype=torch.float64)
    radius = 0.12
    idx, valid = radius_nearest_neighbours(x, y, radius)
    for b in range(2):
        for i in range(40):
            dist = np.linalg.norm(y[b].numpy() - x[b, i].numpy(), axis=1)
            assert idx[b, i].item() == int(np.argmin(dist))
            assert valid[b, i].item() == bool(dist.min() < radius)
    assert 0 < valid.sum() < valid.numel()  # both cases occur


# ---------------------------------------------------------------------------------- grasp_torch


def test_grasp_torch_matches_numpy_gripper():
    rng = np.random.default_rng(0)
    p, a, b = (rng.normal(size=(50, 3)) for _ in range(3))
    w = rng.uniform(0, G.max_width, size=50)
    t = [torch.from_numpy(v) for v in (p, a, b, w)]
    ref = np_grasp_pose(p, a, b, w)
    np.testing.assert_allclose(grasp_pose(*t).numpy(), ref, atol=1e-12)
    np.testing.assert_allclose(gripper_control_points(t[3]).numpy(), G.control_points(w))
    np.testing.assert_allclose(
        symmetric_control_points(gripper_control_points(t[3])).numpy(),
        G.symmetric_control_points(G.control_points(w)),
    )
    kp = grasp_keypoints(*t).numpy()
    np.testing.assert_allclose(kp, transform_points(ref, G.control_points(w)), atol=1e-12)


# ---------------------------------------------------------------------------------- config


def test_config_defaults_and_validation():
    cfg = ShapeGraspLossConfig()
    assert (cfg.lambda_shape, cfg.lambda_grasp, cfg.lambda_6dof) == (0.8, 0.002, 10.0)
    assert (cfg.theta_chamfer, cfg.nn_radius, cfg.top_k, cfg.d0) == (0.0028, 0.1, None, G.d0)
    assert cfg.pos_weight is None
    assert ShapeGraspLossConfig(width_bin_weights=[1] * 10).width_bin_weights == (1.0,) * 10
    for bad, match in [
        (dict(lambda_gs=-1.0), "lambda_gs"),
        (dict(theta_chamfer=0.0), "theta_chamfer"),
        (dict(nn_radius=float("nan")), "nn_radius"),
        (dict(top_k=0), "top_k"),
        (dict(pos_weight=0.0), "pos_weight"),
        (dict(pos_weight=float("inf")), "pos_weight"),
        (dict(gate="yes"), "gate"),
        (dict(pairing="nearest"), "pairing"),
        (dict(gt_contact="both"), "gt_contact"),
        (dict(width_bin_weights=(1.0, 2.0)), "width_bin_weights"),
    ]:
        with pytest.raises(ValueError, match=match):
            ShapeGraspLossConfig(**bad)


# ---------------------------------------------------------------------------------- the gate


def test_gate_blocks_grasp_gradients_of_high_chamfer_samples_only():
    batch = make_batch(b=2, m=48)
    pts = batch["gt_points"].clone()
    pts[0] += 0.005 * torch.randn(48, 3, dtype=torch.float64)  # close: under theta
    pts[1] += torch.tensor([0.06, 0.0, 0.0], dtype=torch.float64)  # far: above theta
    leaves = Leaves(pts)
    res = shape_grasp_loss(leaves.out(), batch)
    assert res.chamfer[0] < 0.0028 < res.chamfer[1]
    assert res.gate.tolist() == [True, False]
    res.loss.backward()
    for grad in leaves.grasp_grads():
        assert torch.all(grad[1] == 0)
        assert torch.any(grad[0] != 0)
    assert torch.any(leaves.points.grad[1] != 0)  # the shape term still trains sample 1

    # Ablation gate=False: grasp gradients reach the far sample as well (its points are still
    # within nn_radius of the GT, so it has labels).
    leaves = Leaves(pts)
    shape_grasp_loss(leaves.out(), batch, ShapeGraspLossConfig(gate=False)).loss.backward()
    for grad in leaves.grasp_grads():
        assert torch.any(grad[1] != 0)


def test_all_gated_off_gives_zero_grasp_loss_and_a_valid_graph():
    batch = make_batch(b=2, m=32)
    leaves = Leaves(batch["gt_points"] + 0.3)
    res = shape_grasp_loss(leaves.out(), batch)
    assert not res.gate.any()
    assert res.loss_grasp.item() == 0.0
    assert res.loss.item() == pytest.approx(0.8 * res.chamfer.mean().item())
    res.loss.backward()
    assert all(torch.all(g == 0) for g in leaves.grasp_grads())
    assert torch.any(leaves.points.grad != 0)


def test_total_loss_composition_and_log_dict():
    batch = make_batch(b=2, m=32)
    res = shape_grasp_loss(Leaves(batch["gt_points"]).out(), batch)
    assert res.gate.all() and res.loss_shape.item() == 0.0
    grasp = res.loss_gs + res.loss_width + 10.0 * res.loss_6dof + res.loss_baseline
    assert res.loss_grasp.item() == pytest.approx(grasp.item())
    assert res.loss.item() == pytest.approx(0.002 * grasp.item())
    logged = res.log_dict()
    assert set(logged) == {
        "loss",
        "loss_shape",
        "loss_grasp",
        "loss_gs",
        "loss_width",
        "loss_6dof",
        "loss_baseline",
        "gate_fraction",
    }
    assert logged["gate_fraction"].item() == 1.0 and not logged["loss"].requires_grad


# ---------------------------------------------------------------------------------- L_gs


def test_masked_topk_mean_picks_the_largest_valid_values():
    values = torch.tensor([[0.1, 5.0, 9.0, 7.0, 3.0], [1.0, 2.0, 3.0, 4.0, 5.0]])
    mask = torch.tensor([[True, True, False, True, True], [False, False, False, False, True]])
    mean, defined = masked_topk_mean(values, mask, k=2)
    assert mean.tolist() == [6.0, 5.0]  # 9 is masked; row 2 has one valid value (k capped)
    assert defined.tolist() == [True, True]
    mean, defined = masked_topk_mean(values, torch.zeros_like(mask), k=2)
    assert mean.tolist() == [0.0, 0.0] and defined.tolist() == [False, False]


def _single_sample(n: int, success, width_bin, logits=None, width_logits=None):
    pts = torch.stack([torch.tensor([float(i), 0.0, 0.0]) for i in range(n)])[None].double()
    success = torch.tensor([success], dtype=torch.float64)
    wbin = torch.tensor([width_bin])
    base = torch.tensor([[0.0, 1.0, 0.0]]).double().expand(1, n, 3)
    appr = torch.tensor([[0.0, 0.0, 1.0]]).double().expand(1, n, 3)
    batch = {
        "points": pts,
        "scale": torch.tensor([0.3], dtype=torch.float64),
        "category": torch.tensor([1]),
        "gt_points": pts,
        "gt_success": success,
        "gt_approach": appr,
        "gt_baseline": base,
        "gt_width": ((wbin.clamp(min=0) + 0.5) * G.bin_size).double(),
        "gt_width_bin": wbin,
    }
    out = Out(
        pts.clone(),
        torch.zeros(1, n, dtype=torch.float64)
        if logits is None
        else torch.tensor([logits]).double(),
        torch.zeros(1, n, 10, dtype=torch.float64)
        if width_logits is None
        else torch.tensor([width_logits]).double(),
        base.clone(),
        appr.clone(),
    )
    return out, batch


def _bce(logit: float, target: float) -> float:
    p = 1 / (1 + math.exp(-logit))
    return -(target * math.log(p) + (1 - target) * math.log(1 - p))


def test_grasp_success_loss_is_the_top_k_bce_of_both_directions():
    logits = [2.0, -1.0, 0.5, -3.0, 1.5]
    success = [1, 1, 0, 0, 1]
    out, batch = _single_sample(5, success, [0, 0, -1, -1, 0], logits=logits)
    bces = sorted((_bce(z, t) for z, t in zip(logits, success)), reverse=True)
    res = shape_grasp_loss(out, batch, ShapeGraspLossConfig(top_k=2))
    # Identical clouds: both directions pair i <-> i, so L_gs = mean of the two largest BCEs.
    assert res.loss_gs.item() == pytest.approx((bces[0] + bces[1]) / 2)
    res = shape_grasp_loss(out, batch, ShapeGraspLossConfig(top_k=100))  # k capped at 5
    assert res.loss_gs.item() == pytest.approx(sum(bces) / 5)


def test_default_grasp_success_loss_is_the_bce_over_all_pairs_with_an_optional_pos_weight():
    logits = [2.0, -1.0, 0.5, -3.0, 1.5]
    success = [1, 1, 0, 0, 1]
    out, batch = _single_sample(5, success, [0, 0, -1, -1, 0], logits=logits)
    res = shape_grasp_loss(out, batch, ShapeGraspLossConfig())
    assert res.loss_gs.item() == pytest.approx(sum(_bce(z, t) for z, t in zip(logits, success)) / 5)
    res = shape_grasp_loss(out, batch, ShapeGraspLossConfig(pos_weight=3.0))
    weighted = [(3.0 if t else 1.0) * _bce(z, t) for z, t in zip(logits, success)]
    assert res.loss_gs.item() == pytest.approx(sum(weighted) / 5)


@pytest.mark.parametrize("rate", [0.125, 0.4, 0.7])
def test_all_pair_bce_calibrates_a_constant_score_and_top_k_does_not(rate):
    """A score constant within an object, fitted by each loss: the mean BCE puts it at the
    object's positive rate r, the top-k (k = N/4) BCE at min(4r, 0.5) (issue 14)."""
    n = 64
    success = [1 if i < round(rate * n) else 0 for i in range(n)]
    r = sum(success) / n

    def fitted(cfg: ShapeGraspLossConfig) -> float:
        z = torch.zeros(1, dtype=torch.float64, requires_grad=True)
        opt = torch.optim.LBFGS([z], lr=0.5, max_iter=200, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            out, batch = _single_sample(n, success, [0] * n)
            out = dataclasses.replace(out, grasp_logit=z.expand(1, n))
            loss = shape_grasp_loss(out, batch, cfg).loss_gs
            loss.backward()
            return loss

        opt.step(closure)
        return torch.sigmoid(z).item()

    assert fitted(ShapeGraspLossConfig()) == pytest.approx(r, abs=1e-3)
    assert fitted(ShapeGraspLossConfig(top_k=n // 4)) == pytest.approx(min(4 * r, 0.5), abs=2e-2)


def test_points_beyond_the_radius_get_no_label():
    logits = [2.0, -1.0, 0.5, -3.0, 1.5]
    success = [1, 1, 0, 0, 1]
    out, batch = _single_sample(5, success, [0, 0, -1, -1, 0], logits=logits)
    cfg = ShapeGraspLossConfig(top_k=100, theta_chamfer=10.0)
    ref = shape_grasp_loss(out, batch, cfg)
    # Move the predicted point 3 (target 0, logit -3: tiny BCE) by 0.5 along y: beyond nn_radius
    # of every GT point, it takes no label; GT point 3 is then farther than the radius from every
    # prediction too, so both directions lose that pair and nothing else changes.
    out.points[0, 3, 1] += 0.5
    moved = shape_grasp_loss(out, batch, cfg)
    bces = [_bce(z, t) for i, (z, t) in enumerate(zip(logits, success)) if i != 3]
    assert moved.loss_gs.item() == pytest.approx(sum(bces) / 4)
    assert moved.loss_gs.item() != pytest.approx(ref.loss_gs.item())
    # With a wide radius it takes the label of its nearest GT point again.
    wide = shape_grasp_loss(out, batch, replace(cfg, nn_radius=0.6))
    assert wide.loss_gs.item() == pytest.approx(ref.loss_gs.item())


# ---------------------------------------------------------------------------------- L_gw


def test_width_loss_is_cross_entropy_over_positive_pairs():
    width_logits = [
        [2.0, 1.0, 0.0, -1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 3.0],
        [0.0] * 10,
        [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0],  # GT negative: excluded
    ]
    bins = [0, 3, -1]
    out, batch = _single_sample(3, [1, 1, 0], bins, width_logits=width_logits)

    def ce(z, y):
        return -(z[y] - math.log(sum(math.exp(v) for v in z)))

    expected = (ce(width_logits[0], 0) + ce(width_logits[1], 3)) / 2
    assert shape_grasp_loss(out, batch).loss_width.item() == pytest.approx(expected)
    weights = tuple(float(i + 1) for i in range(10))
    res = shape_grasp_loss(out, batch, ShapeGraspLossConfig(width_bin_weights=weights))
    expected_w = (1.0 * ce(width_logits[0], 0) + 4.0 * ce(width_logits[1], 3)) / 2
    assert res.loss_width.item() == pytest.approx(expected_w)


# ---------------------------------------------------------------------------------- L_6dof


def _grasp(seed=0, n=8):
    g = torch.Generator().manual_seed(seed)
    p = 0.1 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    b = _unit(torch.randn(n, 3, generator=g, dtype=torch.float64))
    a = _perp_unit(torch.randn(n, 3, generator=g, dtype=torch.float64), b)
    w = 0.01 + 0.06 * torch.rand(n, generator=g, dtype=torch.float64)
    return p, a, b, w


def test_keypoint_distance_zero_for_equivalent_grasps():
    p, a, b, w = _grasp()
    zero = torch.zeros(8, dtype=torch.float64)
    torch.testing.assert_close(grasp_keypoint_distance(p, a, b, p, a, b, w), zero)
    # Finger-swapped twin: the same grasp seen from its other contact, p + w b with -b.
    twin = (p + w[:, None] * b, a, -b)
    torch.testing.assert_close(grasp_keypoint_distance(*twin, p, a, b, w), zero)
    assert torch.all(grasp_keypoint_distance(*twin, p, a, b, w, symmetric=False) > 0.01)
    # Flipped predicted baseline at the same point: (p, a, -b) rebuilt with eq. 1 is the GT grasp.
    torch.testing.assert_close(grasp_keypoint_distance(p, a, -b, p, a, b, w), zero)
    flipped_bad = grasp_keypoint_distance(p, a, -b, p, a, b, w, baseline_sign_invariant=False)
    assert torch.all(flipped_bad > 0.005)


def test_keypoint_distance_positive_for_rotated_approach():
    p, a, b, w = _grasp()
    tilted = _unit(a + 0.3 * torch.cross(a, b, dim=-1))  # rotate a about b by ~17 deg
    d = grasp_keypoint_distance(p, tilted, b, p, a, b, w)
    assert torch.all(d > 1e-3)


def test_6dof_loss_is_in_metres():
    # One GT positive and one prediction 0.01 canonical away along x, same orientation:
    # every keypoint is off by scale * 0.01 m (the flip and swap alternatives are farther).
    for scale in (0.2, 0.5):
        out, batch = _single_sample(1, [1], [4])
        batch["scale"] = torch.tensor([scale], dtype=torch.float64)
        out.points[0, 0, 0] += 0.01
        res = shape_grasp_loss(out, batch)
        assert res.loss_6dof.item() == pytest.approx(scale * 0.01, rel=1e-9)
        # gt_contact="pred": only the orientation is measured.
        res = shape_grasp_loss(out, batch, ShapeGraspLossConfig(gt_contact="pred"))
        assert res.loss_6dof.item() == pytest.approx(0.0, abs=1e-12)


def test_baseline_term_charges_the_sign_the_keypoint_term_barely_sees():
    """On a thin wall (one bin, 4 mm) a baseline pointing out of the object costs the keypoint
    term only the width; L_b charges it 2 (cos = -1) and 0 for the right sign."""
    out, batch = _single_sample(1, [1], [0])
    right = shape_grasp_loss(out, batch)
    assert right.loss_baseline.item() == pytest.approx(0.0, abs=1e-12)
    flipped = dataclasses.replace(out, baseline=-out.baseline)
    wrong = shape_grasp_loss(flipped, batch)
    assert wrong.loss_baseline.item() == pytest.approx(2.0, rel=1e-9)
    assert wrong.loss_6dof.item() <= batch["gt_width"].item() + 1e-9
    # a quarter turn: 1 - cos 90 deg
    turned = dataclasses.replace(out, baseline=torch.tensor([[[1.0, 0.0, 0.0]]]).double())
    assert shape_grasp_loss(turned, batch).loss_baseline.item() == pytest.approx(1.0, rel=1e-9)
    paper = ShapeGraspLossConfig(lambda_baseline=0.0)
    res = shape_grasp_loss(flipped, batch, paper)
    assert res.loss_grasp.item() == pytest.approx(
        (res.loss_gs + res.loss_width + 10.0 * res.loss_6dof).item()
    )


def test_6dof_gradient_stops_at_points_by_default():
    batch = make_batch(b=1, m=32)
    leaves = Leaves(batch["gt_points"] + 0.01)
    res = shape_grasp_loss(leaves.out(), batch, ShapeGraspLossConfig(lambda_shape=0.0))
    res.loss.backward()
    assert leaves.points.grad is None or torch.all(leaves.points.grad == 0)
    leaves = Leaves(batch["gt_points"] + 0.01)
    cfg = ShapeGraspLossConfig(lambda_shape=0.0, detach_contact=False)
    shape_grasp_loss(leaves.out(), batch, cfg).loss.backward()
    assert torch.any(leaves.points.grad != 0)


def test_pairings_agree_on_identical_clouds():
    batch = make_batch(b=2, m=32)
    out = Leaves(batch["gt_points"]).out()
    a = shape_grasp_loss(out, batch)
    b = shape_grasp_loss(out, batch, ShapeGraspLossConfig(pairing="gt_to_pred"))
    torch.testing.assert_close(a.loss_width, b.loss_width)
    torch.testing.assert_close(a.loss_6dof, b.loss_6dof)


# ---------------------------------------------------------------------------------- inputs


def test_bad_inputs_raise_value_error_naming_the_tensor():
    batch = make_batch(b=2, m=16)
    out = Leaves(batch["gt_points"]).out()
    nan_points = replace(out, points=out.points.detach().clone())
    nan_points.points[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match=r"output\.points has NaN"):
        shape_grasp_loss(nan_points, batch)
    bad = dict(batch, gt_points=batch["gt_points"].clone())
    bad["gt_points"][1, 2, 1] = float("inf")
    with pytest.raises(ValueError, match=r"batch\['gt_points'\] has NaN"):
        shape_grasp_loss(out, bad)
    with pytest.raises(ValueError, match=r"batch\['gt_success'\] must have shape \(B, M\)"):
        shape_grasp_loss(out, dict(batch, gt_success=batch["gt_success"][:, :5]))
    with pytest.raises(ValueError, match=r"output\.width_logits must have shape \(B, N, K\)"):
        shape_grasp_loss(replace(out, width_logits=out.width_logits[..., :7]), batch)
    with pytest.raises(ValueError, match=r"batch\['gt_width_bin'\] must be an integer"):
        shape_grasp_loss(out, dict(batch, gt_width_bin=batch["gt_width_bin"].double()))
    with pytest.raises(ValueError, match=r"batch\['gt_width'\] must be >= 0, and <= 0.08"):
        shape_grasp_loss(out, dict(batch, gt_width=batch["gt_width"] * 1000))  # millimetres
    # a point without a bin keeps its (too wide) distance to the opposite side: accepted
    wide = dict(batch, gt_width=batch["gt_width"].clone())
    wide["gt_width"][batch["gt_width_bin"] < 0] = 0.095
    shape_grasp_loss(out, wide)
    wide["gt_width"][0, int(torch.nonzero(batch["gt_width_bin"][0] >= 0)[0, 0])] = 0.095
    with pytest.raises(ValueError, match=r"gt_width_bin >= 0"):
        shape_grasp_loss(out, wide)
    with pytest.raises(ValueError, match="the batch has no tensor 'gt_approach'"):
        shape_grasp_loss(out, {k: v for k, v in batch.items() if k != "gt_approach"})


def test_module_wrapper_and_real_output_class():
    shape_grasp_ae = pytest.importorskip("scenegrasp.models.shape_grasp_ae")
    batch = make_batch(b=2, m=24, dtype=torch.float32)
    leaves = Leaves(batch["gt_points"] + 0.01)
    stand_in = leaves.out()
    real = shape_grasp_ae.ShapeGraspOutput(
        points=stand_in.points,
        grasp_logit=stand_in.grasp_logit,
        width_logits=stand_in.width_logits,
        baseline=stand_in.baseline,
        approach=stand_in.approach,
    )
    loss = ShapeGraspLoss(theta_chamfer=0.01)
    assert loss.config.theta_chamfer == 0.01
    res = loss(real, batch)
    assert torch.isfinite(res.loss) and res.gate.all()
    res.loss.backward()
    assert all(torch.any(g != 0) for g in leaves.grasp_grads())
    with pytest.raises(ValueError, match="either config"):
        ShapeGraspLoss(ShapeGraspLossConfig(), top_k=3)
