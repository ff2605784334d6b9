"""geometry.boxes and geometry.rotations against independent references."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from scenegrasp.geometry.boxes import box_corners, iou_3d
from scenegrasp.geometry.rotations import rot_y, rotation_error_deg


def test_rot_y_matches_scipy_and_stays_orthonormal():
    theta = np.linspace(-3.0, 3.0, 7)
    R = rot_y(theta)
    np.testing.assert_allclose(R, Rotation.from_euler("y", theta[:, None]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)  # fmt: skip


def test_rotation_error_is_the_turned_angle_and_symmetric_ignores_turns_about_y():
    R = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    np.testing.assert_allclose(rotation_error_deg(R, np.eye(3)), 30.0, atol=1e-9)
    turned = rot_y(np.deg2rad(70.0))
    np.testing.assert_allclose(rotation_error_deg(turned, np.eye(3)), 70.0, atol=1e-9)
    np.testing.assert_allclose(rotation_error_deg(turned, np.eye(3), symmetric=True), 0.0,
                               atol=1e-6)  # fmt: skip


def test_half_overlapping_axis_aligned_boxes_have_iou_one_third():
    size, R = np.ones(3), np.eye(3)
    iou = iou_3d((size, R, np.array([0.5, 0.0, 0.0])), (size, R, np.zeros(3)), symmetric=False)
    np.testing.assert_allclose(iou, 0.5 / 1.5, atol=1e-9)
    corners = box_corners(size, R, np.zeros(3))
    np.testing.assert_allclose(np.abs(corners), 0.5)
    assert len({tuple(c) for c in corners}) == 8
