"""Physics check of predicted grasps on ground-truth scene objects (PyBullet), per category."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scenegrasp.evaluation.grasp_physics import (
    PhysicsEvalConfig,
    gravity_frame,
    physics_success,
    select_grasps,
)
from scenegrasp.evaluation.grasp_success import GraspSet, SceneGeometry, SceneObject
from scenegrasp.gripper import grasp_pose

R, H = 0.03, 0.12


def _scene(table=(0.0, 0.0, 1.0, 0.0), rotation: np.ndarray | None = None) -> SceneGeometry:
    """A can-sized cylinder standing on the table z = 0 of a world turned by ``rotation``."""
    turn = np.eye(4) if rotation is None else rotation
    pose = np.eye(4)
    pose[2, 3] = H / 2
    cylinder = trimesh.creation.cylinder(radius=R, height=H, sections=64)
    plane = np.append(turn[:3, :3] @ table[:3], table[3])
    return SceneGeometry([SceneObject.from_mesh(1, "can", cylinder, turn @ pose)], plane)


def _lateral(width: float, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """(1, 4, 4) horizontal grasp centred at (x, y, H/2): approach +y, closing +x."""
    return grasp_pose(np.array([x - width / 2, y, H / 2]), [0, 1.0, 0], [1.0, 0, 0], width)[None]


# across the diameter; pads beyond the centre so that the palm cuts 6 mm into the cylinder;
# closing on air beside it
GOOD, DEEP, BESIDE = _lateral(2 * R), _lateral(2 * R, y=0.7 * R), _lateral(0.04, x=0.15)


def _grasps(turn: np.ndarray | None = None) -> GraspSet:
    poses = np.concatenate([GOOD, DEEP, BESIDE])
    if turn is not None:
        poses = turn @ poses
    return GraspSet(poses, np.array([2 * R, 2 * R, 0.04]), np.array([0.9, 0.8, 0.7]))


def test_good_cylinder_grasp_holds_and_bad_ones_do_not():
    counts = physics_success([(_scene(), _grasps())])
    can = counts["can"]
    assert (can.total, can.held) == (3, 1)
    assert can.reasons == {"held": 1, "collision": 1, "no_contact": 1}
    assert counts["all"].success_rate == pytest.approx(1 / 3)
    # simulating the colliding grasp too: PyBullet finds the hand inside the object
    sim_all = physics_success([(_scene(), _grasps())],
                              PhysicsEvalConfig(require_collision_free=False))  # fmt: skip
    assert sim_all["can"].reasons == {"held": 1, "collision_at_start": 1, "no_contact": 1}


def test_scene_frame_is_turned_so_that_gravity_is_against_the_table_normal():
    """The same scene seen by a tilted camera: the same outcomes (gravity follows the table)."""
    angle = np.radians(70)
    turn = np.eye(4)
    turn[:3, :3] = [
        [1, 0, 0],
        [0, np.cos(angle), -np.sin(angle)],
        [0, np.sin(angle), np.cos(angle)],
    ]
    scene = _scene(rotation=turn)
    world = gravity_frame(scene)
    np.testing.assert_allclose(world[:3, :3] @ scene.table[:3], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(world[:3, :3] @ world[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(world[:3, :3]) == pytest.approx(1.0)
    counts = physics_success([(scene, _grasps(turn))], PhysicsEvalConfig(max_per_frame=1))
    assert counts["can"].reasons == {"held": 1}  # only the best-scored grasp was simulated


def test_selection_keeps_the_best_scored_above_the_threshold():
    scores = np.array([0.2, 0.9, 0.5, 0.7, 0.1])
    np.testing.assert_array_equal(select_grasps(scores, 0.3, None), [1, 3, 2])
    np.testing.assert_array_equal(select_grasps(scores, 0.0, 2), [1, 3])
    assert len(select_grasps(scores, 1.0, None)) == 0
    assert physics_success([(_scene(), _grasps())], PhysicsEvalConfig(score_threshold=1.0)) == {
        "all": physics_success([])["all"]
    }
    with pytest.raises(ValueError, match="max_per_frame"):
        PhysicsEvalConfig(max_per_frame=-1)


def test_parallel_workers_give_the_serial_counts():
    frames = [(_scene(), _grasps()), (_scene(), _grasps())]
    serial = physics_success(frames, PhysicsEvalConfig(require_collision_free=False), workers=1)
    parallel = physics_success(frames, PhysicsEvalConfig(require_collision_free=False), workers=2)
    assert {k: (v.total, v.held, dict(v.reasons)) for k, v in serial.items()} == {
        k: (v.total, v.held, dict(v.reasons)) for k, v in parallel.items()
    }
