import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scenegrasp.gripper import (
    PandaGripper,
    grasp_params_from_pose,
    grasp_pose,
    orthonormal_grasp_axes,
    transform_points,
)

G = PandaGripper()


def _random_grasps(n, seed=0):
    rng = np.random.default_rng(seed)
    return (
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 3)),
        rng.uniform(0, G.max_width, size=n),
    )


def test_pose_is_rigid_and_matches_paper_equation():
    p, a, b, w = _random_grasps(200)
    pose = grasp_pose(p, a, b, w)
    rot = pose[:, :3, :3]
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, 1, 2), np.tile(np.eye(3), (200, 1, 1)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    a_n, b_n = orthonormal_grasp_axes(a, b)
    # eq. 1: R = [b, a x b, a], t = p + w/2 b - d0 a
    np.testing.assert_allclose(rot[:, :, 0], b_n, atol=1e-12)
    np.testing.assert_allclose(rot[:, :, 2], a_n, atol=1e-12)
    np.testing.assert_allclose(pose[:, :3, 3], p + w[:, None] / 2 * b_n - G.d0 * a_n, atol=1e-12)
    np.testing.assert_array_equal(pose[:, 3], np.tile([0, 0, 0, 1.0], (200, 1)))


def test_pose_round_trip():
    p, a, b, w = _random_grasps(50, seed=1)
    contact, a2, b2 = grasp_params_from_pose(grasp_pose(p, a, b, w), w)
    a_n, b_n = orthonormal_grasp_axes(a, b)
    np.testing.assert_allclose(contact, p, atol=1e-12)
    np.testing.assert_allclose(a2, a_n, atol=1e-12)
    np.testing.assert_allclose(b2, b_n, atol=1e-12)


def test_contacts_sit_between_the_pads():
    """The contact p and its opposite p + w b lie on the pad centres' line, at z = d0."""
    p, a, b, w = _random_grasps(20, seed=2)
    pose = grasp_pose(p, a, b, w)
    _, b_n = orthonormal_grasp_axes(a, b)
    inv = np.linalg.inv(pose)
    for q, x in ((p, -w / 2), (p + w[:, None] * b_n, w / 2)):
        local = np.einsum("nij,nj->ni", inv[:, :3, :3], q) + inv[:, :3, 3]
        np.testing.assert_allclose(local, np.stack([x, 0 * x, 0 * x + G.d0], axis=1), atol=1e-12)


def test_collision_boxes_leave_the_opening_free():
    boxes = G.collision_boxes(0.05)
    palm, left, right = boxes
    assert left[0, 0] + left[1, 0] == pytest.approx(-0.025)  # inner face of the -x finger
    assert right[0, 0] - right[1, 0] == pytest.approx(0.025)
    for finger in (left, right):
        assert finger[0, 2] - finger[1, 2] == pytest.approx(G.finger_mount_z)
        assert finger[0, 2] + finger[1, 2] == pytest.approx(G.fingertip_z)
    assert palm[0, 2] + palm[1, 2] == pytest.approx(G.finger_mount_z)
    assert palm[1, 0] == pytest.approx(G.palm_half_width)
    # back-off sweeps every box towards -z and leaves its +z end in place
    swept = G.collision_boxes(0.05, backoff=0.05)
    np.testing.assert_allclose(swept[:, 0, 2] + swept[:, 1, 2], boxes[:, 0, 2] + boxes[:, 1, 2])
    np.testing.assert_allclose(
        swept[:, 0, 2] - swept[:, 1, 2], boxes[:, 0, 2] - boxes[:, 1, 2] - 0.05
    )
    # widths beyond the hand's range are clipped
    np.testing.assert_allclose(G.collision_boxes(0.2), G.collision_boxes(G.max_width))
    assert G.collision_boxes(np.full((4, 2), 0.03)).shape == (4, 2, 3, 2, 3)


def test_control_points_and_their_symmetric_twin():
    pts = G.control_points(np.array([0.04, 0.06]))
    assert pts.shape == (2, 5, 3)
    np.testing.assert_allclose(pts[1, :, 0], [0, -0.03, 0.03, -0.03, 0.03])
    twin = PandaGripper.symmetric_control_points(pts)
    # swapping the fingers is the 180 degree rotation about the approach axis
    rot_z = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    np.testing.assert_allclose(twin, pts @ rot_z.T, atol=1e-12)
    pose = grasp_pose(*[x[:2] for x in _random_grasps(2, seed=3)[:3]], np.array([0.04, 0.06]))
    assert transform_points(pose, pts).shape == (2, 5, 3)


def test_width_bins():
    np.testing.assert_array_equal(
        G.width_to_bin([0.0, 0.0079, 0.008, 0.0799, 0.08, 0.2]), [0, 0, 1, 9, 9, 9]
    )
    np.testing.assert_allclose(G.bin_to_width(np.arange(10)), 0.004 + 0.008 * np.arange(10))
    np.testing.assert_array_equal(G.width_to_bin(G.bin_to_width(np.arange(10))), np.arange(10))


def test_degenerate_axes_are_refused():
    with pytest.raises(ValueError, match="zero length"):
        orthonormal_grasp_axes(np.array([[0, 0, 1.0]]), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="parallel"):
        orthonormal_grasp_axes(np.array([[1.0, 0, 0]]), np.array([[2.0, 0, 0]]))
