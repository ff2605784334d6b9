"""The grasp filter against the observed depth: analytic boxes, a slow reference, frames, config."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scenegrasp.config import ConfigError
from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.inference.grasp_filter import GraspFilterConfig, filter_grasps, free_of_points
from scenegrasp.predictions import Grasps

G = PandaGripper()
CFG = GraspFilterConfig(mode="depth", approach_backoff=0.0, tolerance=0.002)


def _slow_free(poses, widths, points, cfg):
    """One grasp, one box, one point at a time."""
    out = []
    for pose, w in zip(poses, widths):
        boxes = G.collision_boxes(min(w + cfg.open_margin, G.max_width), cfg.approach_backoff)
        hit = False
        for centre, half in boxes:
            for x in points:
                local = pose[:3, :3].T @ (x - pose[:3, 3]) - centre
                hit |= bool(np.all(np.abs(local) < half - cfg.tolerance))
        out.append(not hit)
    return np.array(out)


def test_points_in_the_palm_or_a_finger_block_the_grasp_between_the_pads_do_not():
    pose, width = np.eye(4)[None], np.array([0.04])  # open to 6 cm: fingers at x = +-4 cm
    between = np.array([[0.0, 0.0, G.d0]])
    assert free_of_points(pose, width, between, CFG).all()
    for x in ([0.0, 0.0, 0.0], [-0.04, 0.0, 0.085], [0.04, 0.005, 0.1]):
        assert not free_of_points(pose, width, np.array([x]), CFG).any(), x
    # 1.5 mm into the finger's inner face is within the 2 mm tolerance; 3 mm is not
    inner = 0.03  # the finger at -x spans x in [-0.05, -0.03]
    assert free_of_points(pose, width, np.array([[-inner - 0.0015, 0.0, 0.085]]), CFG).all()
    assert not free_of_points(pose, width, np.array([[-inner - 0.003, 0.0, 0.085]]), CFG).any()
    # the approach path: a point 3 cm behind the palm blocks only with a backoff
    behind = np.array([[0.0, 0.0, G.palm_bottom_z - 0.03]])
    assert free_of_points(pose, width, behind, CFG).all()
    swept = dataclasses.replace(CFG, approach_backoff=0.05)
    assert not free_of_points(pose, width, behind, swept).any()


def test_matches_a_slow_loop_and_is_equivariant():
    rng = np.random.default_rng(0)
    n = 40
    contact = rng.uniform(-0.1, 0.1, (n, 3))
    poses = grasp_pose(contact, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                       rng.uniform(0.0, 0.07, n))  # fmt: skip
    widths = rng.uniform(0.0, 0.07, n)
    points = rng.uniform(-0.25, 0.25, (300, 3))
    fast = free_of_points(poses, widths, points, CFG)
    np.testing.assert_array_equal(fast, _slow_free(poses, widths, points, CFG))
    assert 0 < fast.sum() < n  # both outcomes occur
    motion = np.eye(4)
    motion[:3, :3] = Rotation.from_euler("xyz", [20, -40, 75], degrees=True).as_matrix()
    motion[:3, 3] = [0.3, -0.1, 0.8]
    moved = free_of_points(motion @ poses, widths, points @ motion[:3, :3].T + motion[:3, 3], CFG)
    np.testing.assert_array_equal(moved, fast)


def test_filter_drops_grasps_that_reach_through_the_table_in_a_depth_image():
    from scenegrasp.inference.predictor import InferenceObject

    K = np.array([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]])
    depth = np.full((120, 160), 0.58)  # a wall facing the camera, 58 cm away
    depth[:5] = 0.0  # no reading: ignored
    # one grasp approaching the wall head on, its pads 5 mm before it (the fingertips reach
    # 4 mm into it), one approaching sideways, parallel to it (the palm's edge 8 mm before it)
    contact = np.array([[0.0, 0.0, 0.575], [0.0, 0.0, 0.54]])
    approach = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    baseline = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    poses = grasp_pose(contact, approach, baseline, 0.02).astype(np.float32)
    obj = InferenceObject(
        class_id=1, score=0.9, rotation=np.eye(3), translation=np.zeros(3), scale=0.1,
        size=np.ones(3), points=np.zeros((1, 3), np.float32),
        points_canonical=np.zeros((1, 3), np.float32), point_grasp_success=np.ones(1),
        grasps=Grasps(poses, np.full(2, 0.02, np.float32), np.array([0.9, 0.8], np.float32)),
        peak_uv=np.zeros(2),
    )  # fmt: skip
    (kept,) = filter_grasps([obj], depth, K, dataclasses.replace(CFG, approach_backoff=0.05))
    np.testing.assert_allclose(kept.grasp_poses, poses[1:])
    assert kept.grasp_scores.tolist() == pytest.approx([0.8])
    (same,) = filter_grasps([obj], depth, K, GraspFilterConfig(mode="none"))
    assert len(same.grasp_poses) == 2


def test_bad_settings_are_named():
    with pytest.raises(ConfigError, match=r"grasp_filter\.mode"):
        GraspFilterConfig(mode="mesh")
    with pytest.raises(ConfigError, match=r"grasp_filter\.tolerance"):
        GraspFilterConfig(tolerance=-0.001)
    with pytest.raises(ConfigError, match=r"grasp_filter\.stride"):
        GraspFilterConfig(stride=0)


def test_observed_cloud_keeps_one_point_per_voxel():
    from scenegrasp.inference.depth_refine import observed_points
    from scenegrasp.inference.grasp_filter import observed_cloud

    K = np.array([[500.0, 0, 40], [0, 500.0, 30], [0, 0, 1]])
    depth = np.full((60, 80), 0.5)  # 1 mm between pixels at 50 cm
    full = observed_points(depth, K, 1)
    thinned = observed_cloud(depth, K, GraspFilterConfig(mode="depth", stride=1, voxel=0.004))
    cells = np.unique(np.floor(full / 0.004).astype(int), axis=0)
    assert thinned.n == len(cells) < len(full) / 10
    # every observed point has a kept one in its voxel: within a voxel diagonal
    assert thinned.query(full)[0].max() < 0.004 * np.sqrt(3)
    assert observed_cloud(depth, K, GraspFilterConfig(stride=1, voxel=0.0)).n == len(full)
