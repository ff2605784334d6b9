"""Yaw bins: the yaw about the up axis from the direction to the camera, its bins, and decoding."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from scenegrasp.data.scene_targets import canonical_symmetric_rotation
from scenegrasp.encoding.yaw_bins import (
    apply_yaw_bins,
    has_yaw,
    with_yaw,
    yaw_angle,
    yaw_bin_targets,
    yaw_from_bins,
)


def _poses(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    rotation = torch.from_numpy(Rotation.random(n, random_state=seed).as_matrix())
    translation = torch.from_numpy(rng.uniform([-0.3, -0.3, 0.4], [0.3, 0.3, 1.2], (n, 3)))
    return rotation, translation


def _yaw_loop(rotation: np.ndarray, translation: np.ndarray) -> float:
    """Independent reference: rotate the symmetric canonical frame about y until z matches."""
    canonical = canonical_symmetric_rotation(rotation, translation)
    # rotation = canonical @ Ry(psi): the object's z is canonical's z turned about y by psi
    relative = canonical.T @ rotation
    return math.atan2(relative[0, 2], relative[2, 2])


def test_yaw_against_the_symmetric_canonical_frame():
    rotation, translation = _poses(50)
    got = yaw_angle(rotation, translation)
    for k in range(50):
        want = _yaw_loop(rotation[k].numpy(), translation[k].numpy())
        diff = (got[k].item() - want + math.pi) % (2 * math.pi) - math.pi
        assert abs(diff) < 1e-9, k


def test_a_symmetric_canonical_rotation_has_yaw_zero_and_turning_about_up_adds_yaw():
    rotation, translation = _poses(20, seed=1)
    canonical = torch.stack([torch.from_numpy(canonical_symmetric_rotation(r.numpy(), t.numpy()))
                             for r, t in zip(rotation, translation, strict=True)])  # fmt: skip
    assert yaw_angle(canonical, translation).abs().max() < 1e-9
    psi = torch.linspace(-3.0, 3.0, 20, dtype=torch.float64)
    turned = canonical @ torch.from_numpy(
        Rotation.from_euler("y", psi.numpy()[:, None]).as_matrix()
    )
    assert torch.allclose(yaw_angle(turned, translation), psi, atol=1e-9)


def test_with_yaw_keeps_the_up_axis_stays_a_rotation_and_inverts_yaw_angle():
    rotation, translation = _poses(200, seed=2)
    assert torch.allclose(with_yaw(rotation, translation, yaw_angle(rotation, translation)),
                          rotation, atol=1e-9)  # fmt: skip
    new = torch.linspace(-math.pi, math.pi, 200, dtype=torch.float64)
    turned = with_yaw(rotation, translation, new)
    eye = torch.eye(3, dtype=torch.float64).expand(200, 3, 3)
    assert torch.allclose(turned.transpose(1, 2) @ turned, eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(turned), torch.ones(200, dtype=torch.float64))
    assert torch.allclose(turned[:, :, 1], rotation[:, :, 1], atol=1e-12)
    diff = torch.remainder(yaw_angle(turned, translation) - new + math.pi, 2 * math.pi) - math.pi
    assert diff.abs().max() < 1e-9


def test_looking_along_the_up_axis_falls_back_to_camera_axes():
    up_at_camera = torch.tensor([[[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]], dtype=torch.float64)
    # its y column, the up axis, is camera -z: the object's top faces the camera
    assert torch.allclose(up_at_camera[0, :, 1], torch.tensor([0.0, 0, -1], dtype=torch.float64))
    on_axis = torch.tensor([[0.0, 0.0, 0.8]], dtype=torch.float64)  # -t is along the up axis
    yaw = yaw_angle(up_at_camera, on_axis)
    assert torch.isfinite(yaw).all()
    assert torch.allclose(with_yaw(up_at_camera, on_axis, yaw), up_at_camera, atol=1e-12)


@pytest.mark.parametrize("bins", [1, 4, 12])
def test_bin_targets_cover_the_circle_and_decode_back(bins):
    yaw = torch.linspace(-math.pi, math.pi, 1001, dtype=torch.float64)
    index, residual = yaw_bin_targets(yaw, bins)
    assert index.min() >= 0 and index.max() < bins
    assert residual.min() >= -0.5 and residual.max() < 0.5
    width = 2 * math.pi / bins
    centre = index.double() * width
    assert (torch.remainder(yaw - centre + math.pi, 2 * math.pi) - math.pi).abs().max() <= (
        width / 2 + 1e-9
    )
    logits = torch.nn.functional.one_hot(index, bins).double() * 5.0
    residuals = residual[:, None].expand(-1, bins)
    decoded = yaw_from_bins(torch.cat((logits, residuals), dim=1))
    assert (torch.remainder(decoded - yaw + math.pi, 2 * math.pi) - math.pi).abs().max() < 1e-9


def test_bin_zero_is_centred_on_yaw_zero():
    index, residual = yaw_bin_targets(torch.tensor([0.0, 0.2, -0.2, math.pi / 6 + 0.01]), 6)
    assert index.tolist() == [0, 0, 0, 1]
    assert residual[0] == 0.0 and residual[1] > 0 > residual[2]


def test_apply_yaw_bins_changes_only_the_classes_with_a_yaw():
    rotation, translation = _poses(6, seed=3)
    class_id = torch.tensor([1, 2, 3, 4, 5, 6])
    assert has_yaw(class_id).tolist() == [False, False, True, False, True, True]
    assert not has_yaw(torch.tensor([0])).any()
    bins = 8
    target = torch.full((6,), 2 * math.pi / bins * 3 + 0.1, dtype=torch.float64)
    index, residual = yaw_bin_targets(target, bins)
    output = torch.cat((torch.nn.functional.one_hot(index, bins).double(),
                        residual[:, None].expand(-1, bins)), dim=1)  # fmt: skip
    got = apply_yaw_bins(rotation, translation, output, class_id)
    keep = ~has_yaw(class_id)
    assert torch.equal(got[keep], rotation[keep])
    assert torch.allclose(yaw_angle(got[~keep], translation[~keep]), target[~keep], atol=1e-9)
    assert torch.allclose(got[:, :, 1], rotation[:, :, 1], atol=1e-12)
