"""The yaw-bin loss against a slow per-cell loop, its mask (symmetric owners, hidden handles)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from scenegrasp.data.scene_targets import canonical_symmetric_rotation
from scenegrasp.losses.scene import SceneLossConfig, scene_loss
from scenegrasp.losses.yaw_bins import owner_has_yaw, yaw_bin_loss

B, h, w, K = 2, 3, 4, 6
# instance table: classes camera, bottle, mug (handle hidden), mug (handle unknown), laptop
CLASSES = torch.tensor([[3, 1, 6, 6, 5], [5, 6, 2, 3, 0]])
HANDLE = torch.tensor([[-1, -1, 0, -1, -1], [-1, 1, -1, -1, -1]], dtype=torch.int8)


def _batch(seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    instance_map = torch.from_numpy(rng.integers(-1, 5, (B, h, w)))
    instance_map[1][instance_map[1] == 4] = -1  # row 4 of image 1 is padding
    rotation = Rotation.random(B * h * w, random_state=seed).as_matrix()
    t = rng.uniform([-0.3, -0.3, 0.4], [0.3, 0.3, 1.2], (B * h * w, 3))
    pose = np.concatenate((rotation.reshape(-1, 9), t, np.full((B * h * w, 1), 0.2)), axis=1)
    return {
        "pose": torch.from_numpy(pose).float().reshape(B, h, w, 13).permute(0, 3, 1, 2),
        "field_mask": torch.from_numpy(rng.random((B, h, w)) < 0.8) & (instance_map >= 0),
        "instance_map": instance_map,
        "gt_class_id": CLASSES,
        "gt_handle_visible": HANDLE,
    }


def _slow(out: torch.Tensor, batch: dict[str, torch.Tensor]) -> float:
    terms = []
    for b in range(B):
        for i in range(h):
            for j in range(w):
                row = int(batch["instance_map"][b, i, j])
                if not batch["field_mask"][b, i, j] or row < 0:
                    continue
                cls, handle = int(CLASSES[b, row]), int(HANDLE[b, row])
                if cls in (0, 1, 2, 4) or (cls == 6 and handle == 0):
                    continue
                target = batch["pose"][b, :, i, j].double().numpy()
                rot, t = target[:9].reshape(3, 3), target[9:12]
                rel = canonical_symmetric_rotation(rot, t).T @ rot  # Ry(yaw)
                yaw = math.atan2(rel[0, 2], rel[2, 2]) % (2 * math.pi)
                width = 2 * math.pi / K
                k = int(((yaw + width / 2) // width) % K)
                offset = (yaw - k * width + math.pi) % (2 * math.pi) - math.pi
                logits = out[b, :K, i, j].double()
                ce = -float(torch.log_softmax(logits, 0)[k])
                terms.append((ce, abs(float(out[b, K + k, i, j]) - offset / width)))
    ce, l1 = np.array(terms).T
    return float(ce.mean() + l1.mean())


def test_yaw_bin_loss_against_a_slow_loop():
    batch = _batch()
    gen = torch.Generator().manual_seed(0)
    out = {"pose": torch.zeros(B, 13, h, w), "yaw": torch.randn(B, 2 * K, h, w, generator=gen)}
    assert yaw_bin_loss(out, batch).item() == pytest.approx(_slow(out["yaw"], batch), rel=1e-5)


def test_the_mask_leaves_out_symmetric_owners_hidden_handles_and_empty_cells():
    batch = _batch(1)
    got = owner_has_yaw(batch["instance_map"], CLASSES, HANDLE)
    for b in range(B):
        for i in range(h):
            for j in range(w):
                row = int(batch["instance_map"][b, i, j])
                want = (
                    row >= 0
                    and int(CLASSES[b, row]) in (3, 5, 6)
                    and not (int(CLASSES[b, row]) == 6 and int(HANDLE[b, row]) == 0)
                )
                assert bool(got[b, i, j]) == want, (b, i, j)


def test_zero_without_the_head_or_cells_and_weighted_in_the_scene_loss():
    batch = _batch(2)
    pose = torch.zeros(B, 13, h, w, requires_grad=True)
    assert yaw_bin_loss({"pose": pose}, batch).item() == 0.0
    yaw = torch.randn(B, 2 * K, h, w, requires_grad=True)
    empty = dict(batch, field_mask=torch.zeros(B, h, w, dtype=torch.bool))
    loss = yaw_bin_loss({"pose": pose, "yaw": yaw}, empty)
    loss.backward()
    assert loss.item() == 0.0 and torch.all(yaw.grad == 0)
    # the scene loss adds it with its weight
    target = yaw_bin_loss({"pose": pose, "yaw": yaw}, batch).item()
    assert target > 0
    full = _scene_batch(batch)
    outputs = _scene_outputs(yaw)
    terms = scene_loss(outputs, full, SceneLossConfig(yaw_weight=3.0))
    assert terms["loss_yaw"].item() == pytest.approx(3 * target, rel=1e-6)
    assert scene_loss({k: v for k, v in outputs.items() if k != "yaw"}, full)["loss_yaw"] == 0


def _scene_batch(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    H, W = 8 * h, 8 * w
    return {
        **batch,
        "heatmap": torch.zeros(B, 1, H, W),
        "segmentation": torch.zeros(B, H, W, dtype=torch.long),
        "depth_target": torch.zeros(B, 1, H, W),
        "embedding": torch.zeros(B, 4, h, w),
        "embedding_mask": torch.zeros(B, h, w, dtype=torch.bool),
    }


def _scene_outputs(yaw: torch.Tensor) -> dict[str, torch.Tensor]:
    H, W = 8 * h, 8 * w
    return {
        "heatmap_logits": torch.zeros(B, 1, H, W),
        "heatmap": torch.full((B, 1, H, W), 0.5),
        "segmentation": torch.zeros(B, 7, H, W),
        "depth": torch.zeros(B, 1, H, W),
        "embedding": torch.zeros(B, 4, h, w),
        "pose": torch.zeros(B, 13, h, w),
        "yaw": yaw.detach(),
    }
