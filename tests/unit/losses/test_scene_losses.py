"""The stage-2 loss against hand computations, slow loops, and its masks' gradients."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from scenegrasp.encoding.rotation import rotation_to_output
from scenegrasp.losses.scene import (
    LOSS_TERMS,
    SceneLossConfig,
    cell_class_loss,
    depth_loss,
    encode_pose_target,
    heatmap_focal_loss,
    heatmap_loss,
    masked_l1,
    scene_loss,
    segmentation_loss,
)

B, H, W, S, E = 2, 16, 24, 8, 5
h, w = H // S, W // S


def _random_rotations(n: int, gen: torch.Generator) -> torch.Tensor:
    q, _ = torch.linalg.qr(torch.randn(n, 3, 3, generator=gen, dtype=torch.float64))
    q = q * torch.sign(torch.linalg.det(q))[:, None, None]
    return q.float()


def _batch(gen: torch.Generator, field_fraction: float = 0.4) -> dict[str, torch.Tensor]:
    field_mask = torch.rand(B, h, w, generator=gen) < field_fraction
    field_mask[0, 0, 0] = True
    embedding_mask = field_mask & (torch.rand(B, h, w, generator=gen) < 0.7)
    embedding_mask[0, 0, 0] = True
    rot = _random_rotations(B * h * w, gen).reshape(B, h, w, 9).permute(0, 3, 1, 2)
    t = torch.randn(B, 3, h, w, generator=gen)
    s = torch.rand(B, 1, h, w, generator=gen) * 0.3
    pose = torch.cat((rot, t, s), 1) * field_mask[:, None]
    depth_target = torch.rand(B, 1, H, W, generator=gen) * 2
    depth_target[torch.rand(B, 1, H, W, generator=gen) < 0.3] = 0.0
    return {
        "heatmap": torch.rand(B, 1, H, W, generator=gen),
        "segmentation": torch.randint(0, 7, (B, H, W), generator=gen),
        "depth_target": depth_target,
        "embedding": torch.randn(B, E, h, w, generator=gen) * embedding_mask[:, None],
        "pose": pose,
        "field_mask": field_mask,
        "embedding_mask": embedding_mask,
    }


def _outputs(gen: torch.Generator, r: int = 9, grad: bool = False) -> dict[str, torch.Tensor]:
    logits = torch.randn(B, 1, H, W, generator=gen)
    out = {
        "heatmap_logits": logits,
        "segmentation": torch.randn(B, 7, H, W, generator=gen),
        "depth": torch.rand(B, 1, H, W, generator=gen) * 3,
        "embedding": torch.randn(B, E, h, w, generator=gen),
        "pose": torch.randn(B, r + 4, h, w, generator=gen),
    }
    if grad:
        out = {k: v.requires_grad_() for k, v in out.items()}
    out["heatmap"] = torch.sigmoid(out["heatmap_logits"])
    return out


def _slow_masked_l1(pred, target, mask) -> float:
    total, count = 0.0, 0
    for b in range(pred.shape[0]):
        for i in range(pred.shape[2]):
            for j in range(pred.shape[3]):
                if mask[b, i, j]:
                    for c in range(pred.shape[1]):
                        total += abs(float(pred[b, c, i, j]) - float(target[b, c, i, j]))
                        count += 1
    return total / count if count else 0.0


@pytest.fixture
def gen() -> torch.Generator:
    return torch.Generator().manual_seed(0)


def test_masked_l1_matches_a_slow_loop(gen):
    batch, out = _batch(gen), _outputs(gen)
    got = masked_l1(out["embedding"], batch["embedding"], batch["embedding_mask"])
    assert float(got) == pytest.approx(
        _slow_masked_l1(out["embedding"], batch["embedding"], batch["embedding_mask"]), rel=1e-5
    )


def test_masked_l1_hand_computed():
    pred = torch.tensor([[[[1.0, 2.0]], [[3.0, 4.0]]]])  # (1, 2, 1, 2)
    target = torch.zeros_like(pred)
    mask = torch.tensor([[[True, False]]])
    assert float(masked_l1(pred, target, mask)) == pytest.approx((1 + 3) / 2)


def test_zero_mask_gives_zero_not_nan_and_no_gradient(gen):
    pred = torch.randn(B, E, h, w, generator=gen, requires_grad=True)
    value = masked_l1(pred, torch.zeros_like(pred), torch.zeros(B, h, w, dtype=torch.bool))
    value.backward()
    assert float(value.detach()) == 0.0 and torch.equal(pred.grad, torch.zeros_like(pred))
    depth = torch.rand(B, 1, H, W, requires_grad=True)
    d = depth_loss(depth, torch.zeros(B, 1, H, W))
    d.backward()
    assert float(d) == 0.0 and not torch.isnan(depth.grad).any()
    logits = torch.randn(B, 7, H, W, requires_grad=True)
    ce = segmentation_loss(logits, torch.full((B, H, W), -100))
    ce.backward()
    assert float(ce) == 0.0 and torch.equal(logits.grad, torch.zeros_like(logits))


def test_masks_really_mask_gradients(gen):
    batch, out = _batch(gen), _outputs(gen, grad=True)
    out["pose"].retain_grad()
    result = scene_loss(out, batch)
    result["loss"].backward()
    outside_field = ~batch["field_mask"][:, None].expand_as(out["pose"])
    assert torch.all(out["pose"].grad[outside_field] == 0)
    assert torch.all(out["pose"].grad[~outside_field] != 0)
    outside_emb = ~batch["embedding_mask"][:, None].expand_as(out["embedding"])
    assert torch.all(out["embedding"].grad[outside_emb] == 0)
    assert torch.all(out["embedding"].grad[~outside_emb] != 0)
    no_depth = batch["depth_target"] <= 0
    assert torch.all(out["depth"].grad[no_depth] == 0)
    assert torch.all(out["depth"].grad[~no_depth] != 0)


def test_non_finite_prediction_outside_the_mask_stays_out():
    pred = torch.tensor([[[[1.0, math.nan]]]])
    mask = torch.tensor([[[True, False]]])
    assert float(masked_l1(pred, torch.zeros_like(pred), mask)) == 1.0


def test_scene_loss_matches_hand_computation(gen):
    batch, out = _batch(gen), _outputs(gen)
    cfg = SceneLossConfig(heatmap_weight=100, embedding_weight=0.1, pose_weight=0.1,
                          segmentation_weight=1, depth_weight=1)  # fmt: skip
    result = scene_loss(out, batch, cfg)
    hm = ((out["heatmap"] - batch["heatmap"]) ** 2).mean()
    emb = _slow_masked_l1(out["embedding"], batch["embedding"], batch["embedding_mask"])
    pose = _slow_masked_l1(out["pose"], batch["pose"][:, :13], batch["field_mask"])  # 9d: as is
    ce = F.cross_entropy(out["segmentation"], batch["segmentation"])
    valid = batch["depth_target"] > 0
    diff = (out["depth"] - batch["depth_target"]).abs()[valid]
    sl1 = torch.where(diff < 1, 0.5 * diff**2, diff - 0.5).mean()
    expected = {
        "loss_heatmap": 100 * float(hm),
        "loss_embedding": 0.1 * emb,
        "loss_pose": 0.1 * pose,
        "loss_segmentation": float(ce),
        "loss_depth": float(sl1),
    }
    for key, value in expected.items():
        assert float(result[key]) == pytest.approx(value, rel=1e-5), key
    assert set(LOSS_TERMS) <= set(result)
    assert float(result["loss"]) == pytest.approx(sum(expected.values()), rel=1e-5)
    assert float(heatmap_loss(out["heatmap"], batch["heatmap"])) == pytest.approx(float(hm))


def test_weights_come_from_the_config(gen):
    batch, out = _batch(gen), _outputs(gen)
    base = scene_loss(out, batch)
    doubled = scene_loss(out, batch, SceneLossConfig(heatmap_weight=200.0, depth_weight=0.0))
    assert float(doubled["loss_heatmap"]) == pytest.approx(2 * float(base["loss_heatmap"]))
    assert float(doubled["loss_depth"]) == 0.0
    assert float(doubled["loss_pose"]) == pytest.approx(float(base["loss_pose"]))


def test_pose_target_in_6d_representation(gen):
    batch = _batch(gen)
    target = encode_pose_target(batch["pose"], "6d")
    assert target.shape == (B, 10, h, w)
    b, i, j = 0, 0, 0  # a masked cell
    matrix = batch["pose"][b, :9, i, j].reshape(3, 3)
    torch.testing.assert_close(target[b, :6, i, j], rotation_to_output(matrix, "6d"))
    torch.testing.assert_close(target[b, 6:, i, j], batch["pose"][b, 9:, i, j])
    out = _outputs(gen, r=6)
    result = scene_loss(out, batch, representation="6d")
    expected = _slow_masked_l1(out["pose"], target, batch["field_mask"])
    assert float(result["loss_pose"]) == pytest.approx(0.1 * expected, rel=1e-5)
    parts = [float(result[k]) for k in ("pose_rotation", "pose_translation", "pose_scale")]
    assert sum(p * c for p, c in zip(parts, (6, 3, 1))) / 10 == pytest.approx(expected, rel=1e-5)
    with pytest.raises(ValueError, match="does not fit"):
        scene_loss(_outputs(gen, r=9), batch, representation="6d")


def test_config_rejects_negative_weights():
    with pytest.raises(ValueError, match="pose_weight"):
        SceneLossConfig(pose_weight=-1)


def _slow_focal(logits: torch.Tensor, target: torch.Tensor) -> float:
    total, positives = 0.0, 0
    for x, t in zip(logits.flatten().tolist(), target.flatten().tolist(), strict=True):
        p = 1.0 / (1.0 + math.exp(-x))
        if t >= 1.0:
            total -= (1 - p) ** 2 * math.log(p)
            positives += 1
        else:
            total -= (1 - t) ** 4 * p**2 * math.log(1 - p)
    return total / max(positives, 1)


def test_focal_heatmap_loss_matches_a_slow_loop(gen):
    logits = torch.randn(B, 1, H, W, generator=gen, dtype=torch.float64)
    target = torch.rand(B, 1, H, W, generator=gen, dtype=torch.float64) * 0.9
    target[0, 0, 3, 5] = target[1, 0, 10, 2] = 1.0
    got = heatmap_focal_loss(logits, target).item()
    assert got == pytest.approx(_slow_focal(logits, target), rel=1e-9)
    # no positive: divided by 1, not 0; a perfect heatmap costs ~0
    assert math.isfinite(heatmap_focal_loss(logits, target * 0.5).item())
    perfect = torch.where(
        target >= 1, torch.full_like(target, 30.0), torch.full_like(target, -30.0)
    )
    assert heatmap_focal_loss(perfect, target).item() < 1e-10


def test_focal_is_selected_by_the_config_and_reads_the_logits(gen):
    batch, out = _batch(gen), _outputs(gen)
    batch["heatmap"][0, 0, 1, 1] = 1.0
    cfg = SceneLossConfig(heatmap_loss="focal", heatmap_weight=2.0)
    terms = scene_loss(out, batch, cfg)
    expected = 2.0 * heatmap_focal_loss(out["heatmap_logits"], batch["heatmap"])
    assert terms["loss_heatmap"].item() == pytest.approx(expected.item(), rel=1e-6)
    with pytest.raises(ValueError, match="heatmap_loss"):
        SceneLossConfig(heatmap_loss="l2")


def _slow_class_balanced_ce(logits: torch.Tensor, labels: torch.Tensor) -> float:
    per_class: dict[int, list[float]] = {}
    for b in range(labels.shape[0]):
        for i in range(labels.shape[1]):
            for j in range(labels.shape[2]):
                c = int(labels[b, i, j])
                if c == -100:
                    continue
                log_p = torch.log_softmax(logits[b, :, i, j], dim=0)[c]
                per_class.setdefault(c, []).append(-float(log_p))
    return sum(sum(v) / len(v) for v in per_class.values()) / len(per_class)


def test_class_balanced_segmentation_matches_a_slow_loop_and_ignores_background_area(gen):
    logits = torch.randn(B, 7, H, W, generator=gen, dtype=torch.float64)
    labels = torch.zeros(B, H, W, dtype=torch.long)
    labels[0, 2:5, 3:6] = 2  # a small bowl
    labels[1, 8:10, 1:3] = 5  # a small laptop
    labels[1, 0, 0] = -100
    got = segmentation_loss(logits, labels, balance="class").item()
    assert got == pytest.approx(_slow_class_balanced_ce(logits, labels), rel=1e-9)
    # background pixels each cost the same: more of them leave the balanced loss unchanged,
    # while the pixel mean moves towards the background's cost
    uniform = torch.zeros(B, 7, H, W, dtype=torch.float64)
    uniform[:, 0] = 3.0
    small = segmentation_loss(uniform, labels, balance="class").item()
    wide = torch.cat((uniform, uniform), dim=-1)
    wide_labels = torch.cat((labels, torch.zeros_like(labels)), dim=-1)
    assert segmentation_loss(wide, wide_labels, balance="class").item() == pytest.approx(small)
    assert segmentation_loss(wide, wide_labels).item() < segmentation_loss(uniform, labels).item()
    assert segmentation_loss(logits, torch.full_like(labels, -100), balance="class").item() == 0.0


def test_segmentation_balance_is_selected_by_the_config(gen):
    batch, out = _batch(gen), _outputs(gen)
    pixel = scene_loss(out, batch, SceneLossConfig())["loss_segmentation"].item()
    balanced = scene_loss(out, batch, SceneLossConfig(segmentation_balance="class"))
    expected = segmentation_loss(out["segmentation"], batch["segmentation"], balance="class")
    assert balanced["loss_segmentation"].item() == pytest.approx(expected.item(), rel=1e-6)
    assert balanced["loss_segmentation"].item() != pytest.approx(pixel)
    with pytest.raises(ValueError, match="segmentation_balance"):
        SceneLossConfig(segmentation_balance="objects")


def test_cell_class_loss_reads_each_cells_centre_pixel_and_is_zero_without_the_head(gen):
    batch, out = _batch(gen), _outputs(gen)
    assert scene_loss(out, batch)["loss_cell_class"].item() == 0.0  # no cell_class output
    out["cell_class"] = torch.randn(B, 7, h, w, generator=gen, dtype=torch.float64)
    labels = batch["segmentation"]
    total = 0.0
    for b in range(B):  # slow loop: the pixel at the middle of each S x S cell (row-major)
        for i in range(h):
            for j in range(w):
                c = int(labels[b, i * S + S // 2, j * S + S // 2])
                total -= float(torch.log_softmax(out["cell_class"][b, :, i, j], dim=0)[c])
    got = cell_class_loss(out, labels, stride=S).item()
    assert got == pytest.approx(total / (B * h * w), rel=1e-9)
    terms = scene_loss(out, batch, SceneLossConfig(cell_class_weight=2.0))
    assert terms["loss_cell_class"].item() == pytest.approx(2 * got, rel=1e-6)
    with pytest.raises(ValueError, match="cell_class logits"):
        cell_class_loss(out, labels[:, :S], S)  # labels of half the image
