"""Physics check of parallel-jaw grasps (PyBullet DIRECT): hand-built grasps on simple objects."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.grasps.physics import (
    GraspOutcome,
    GraspResult,
    PhysicsConfig,
    PhysicsGraspChecker,
    PhysicsJob,
    check_grasps_parallel,
    check_labels,
    convex_decomposition,
    decomposition,
    hand_urdf,
)
from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.objects.grasp_labels import GraspLabels

DOWN = np.array([0.0, 0.0, -1.0])  # approach from above (world z is up)


def top_grasp(contact, width: float, baseline=(1.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) grasp approaching from above whose -x finger touches ``contact``."""
    return grasp_pose(np.asarray(contact, float), DOWN, np.asarray(baseline, float), width)


@pytest.fixture(scope="module")
def checker():
    with PhysicsGraspChecker() as ch:
        yield ch


@pytest.fixture(scope="module")
def box5() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(0.05, 0.05, 0.08))  # 5 x 5 cm, 8 cm tall


@pytest.fixture(scope="module")
def l_shape() -> trimesh.Trimesh:
    """Concave: a horizontal arm (x in [-0.05, 0.05]) and an upright at x in [0.01, 0.05]."""
    arm = trimesh.creation.box(extents=(0.1, 0.04, 0.04))
    upright = trimesh.creation.box(extents=(0.04, 0.04, 0.1))
    upright.apply_translation([0.03, 0.0, 0.03])
    return arm.union(upright)


def _assert_held_and_lifted(o: GraspOutcome, cfg: PhysicsConfig) -> None:
    assert o.result is GraspResult.HELD, o
    assert o.held and o.reason == "held"
    # moved with the hand: lifted by about lift_height, little slip inside the hand
    assert abs(o.translation - cfg.lift_height) < 0.02, o
    assert o.slip < 0.01, o


def test_box_5cm_across_from_above_is_held(checker, box5):
    (o,) = checker.check(box5, np.eye(4), top_grasp([-0.025, 0.0, 0.0], 0.05), 0.05)
    _assert_held_and_lifted(o, checker.config)
    assert o.final_width == pytest.approx(0.05, abs=0.005)  # fingers rest on the faces


def test_grasp_10cm_to_the_side_closes_on_air(checker, box5):
    (o,) = checker.check(box5, np.eye(4), top_grasp([-0.025, 0.10, 0.0], 0.05), 0.05)
    assert o.result is GraspResult.NO_CONTACT_AFTER_CLOSE, o
    assert not o.held
    assert o.final_width < 0.003  # closed fully
    assert o.translation < 1e-6  # the object was never touched


def test_box_wider_than_w_max_cannot_be_grasped_across(checker):
    box12 = trimesh.creation.box(extents=(0.12, 0.05, 0.08))
    (o,) = checker.check(box12, np.eye(4), top_grasp([-0.06, 0.0, 0.0], 0.12), 0.12)
    assert not o.held
    assert o.result is GraspResult.COLLISION_AT_START, o  # fingers at +-4 cm are inside


def test_cylinder_across_diameter_is_held(checker):
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.08, sections=48)
    (o,) = checker.check(cyl, np.eye(4), top_grasp([-0.02, 0.0, 0.0], 0.04), 0.04)
    _assert_held_and_lifted(o, checker.config)


def test_grasp_in_penetration_is_collision_at_start(checker, box5):
    # 3 cm lower: the palm (bottom at 4.5 cm above the pads) cuts into the top of the box
    (o,) = checker.check(box5, np.eye(4), top_grasp([-0.025, 0.0, -0.03], 0.05), 0.05)
    assert o.result is GraspResult.COLLISION_AT_START, o
    assert o.sim_time == 0.0


def test_same_inputs_same_outcomes_in_any_order(checker, box5):
    good = top_grasp([-0.025, 0.0, 0.01], 0.05)
    off = top_grasp([-0.025, 0.018, 0.03], 0.05)  # off-centre, near the top edge
    a = checker.check(box5, np.eye(4), np.stack([good, off]), [0.05, 0.05])
    b = checker.check(box5, np.eye(4), np.stack([off, good]), [0.05, 0.05])
    with PhysicsGraspChecker() as other:
        c = other.check(box5, np.eye(4), good, 0.05)
    assert a == [b[1], b[0]]  # dataclass equality: bitwise-identical floats
    assert a[0] == c[0]


def test_world_placement_of_object_and_grasps(checker, box5):
    """Object and grasp moved/rotated together about the vertical: same result, still held."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 37, degrees=True).as_matrix()
    T[:3, 3] = [0.4, -0.3, 0.8]
    (o,) = checker.check(box5, T, T @ top_grasp([-0.025, 0.0, 0.0], 0.05), 0.05)
    _assert_held_and_lifted(o, checker.config)


def test_gravity_direction_is_configurable(box5):
    """Camera-style world (gravity along +y): grasp 'from above' means approach along +y."""
    cfg = PhysicsConfig(gravity_direction=(0.0, 1.0, 0.0))
    g = grasp_pose(
        np.array([-0.025, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0, 0]), 0.05
    )
    Ry = np.eye(4)  # box tall axis along y
    Ry[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    with PhysicsGraspChecker(cfg) as ch:
        (o,) = ch.check(box5, Ry, g, 0.05)
    _assert_held_and_lifted(o, cfg)
    assert o.displacement[1] == pytest.approx(-cfg.lift_height, abs=0.02)  # lifted towards -y


def test_slippery_heavy_object_is_dropped(box5):
    # mu = 0.02 * 0.8, 40 N per finger: friction holds 1.28 N < 9.81 N of weight (1 kg, clamped).
    # No shake and a short, slow lift: only gravity can pull it out (lift acceleration ~1 m/s^2).
    cfg = PhysicsConfig(
        pad_friction=0.02, density=5000.0, shake_cycles=0, lift_height=0.05, early_exit=False
    )
    with PhysicsGraspChecker(cfg) as ch:
        assert ch.object_mass(box5) == pytest.approx(1.0)  # clamped
        (o,) = ch.check(box5, np.eye(4), top_grasp([-0.025, 0.0, 0.0], 0.05), 0.05)
    assert o.result is GraspResult.DROPPED, o
    dx, dy, dz = o.displacement
    assert dz < -0.5 and abs(dx) < 0.05 and abs(dy) < 0.05, o  # fell freely along world -z
    assert o.translation == pytest.approx(np.linalg.norm(o.displacement))


def test_mass_from_volume_and_density(checker, box5):
    assert checker.object_mass(box5) == pytest.approx(0.05 * 0.05 * 0.08 * 500.0)
    tiny = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    assert checker.object_mass(tiny) == pytest.approx(0.05)  # clamped up


def test_concave_mesh_uses_vhacd_and_cache(l_shape, tmp_path):
    assert not l_shape.is_convex
    grasp = top_grasp([-0.04, -0.02, 0.0], 0.04, baseline=(0.0, 1.0, 0.0))  # across the arm
    cfg = PhysicsConfig(cache_dir=str(tmp_path))
    decomposition._MEMORY_CACHE.clear()
    before = decomposition._CACHE_STATS.copy()
    with PhysicsGraspChecker(cfg) as ch:
        (o,) = ch.check(l_shape, np.eye(4), grasp, 0.04)
    _assert_held_and_lifted(o, cfg)
    assert decomposition._CACHE_STATS["computed"] == before["computed"] + 1
    assert len(list(tmp_path.glob("*.obj"))) == 1
    hulls = convex_decomposition(l_shape, cfg)  # memory hit
    assert decomposition._CACHE_STATS["memory"] == before["memory"] + 1
    assert len(hulls) >= 2 and all(h.is_convex for h in hulls)
    decomposition._MEMORY_CACHE.clear()
    again = convex_decomposition(l_shape, cfg)  # disk hit
    assert decomposition._CACHE_STATS["disk"] == before["disk"] + 1
    assert np.allclose(sum(h.volume for h in again), sum(h.volume for h in hulls))

    # the convex hull fills the L's corner, so the palm now starts inside the "object"
    with PhysicsGraspChecker(dataclasses.replace(cfg, decomposition="convex_hull")) as ch:
        (o_hull,) = ch.check(l_shape, np.eye(4), grasp, 0.04)
    assert o_hull.result is GraspResult.COLLISION_AT_START


def test_check_labels_counts():
    """Synthetic labels on a canonical box (y up), 5 x 12 x 5 cm at metric scale."""
    ext = np.array([0.05, 0.12, 0.05])
    scale = float(np.linalg.norm(ext))
    mesh = trimesh.creation.box(extents=ext / scale)  # unit diagonal
    # positives 2 cm below the top (room for the palm), approach from above, across x
    pos_pts = np.array([[-0.025, 0.04, 0.0], [0.025, 0.04, 0.0], [-0.025, 0.035, 0.01]]) / scale
    pos_normals = np.array([[-1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0]])
    neg_pts = np.array([[0.0, 0.06, 0.0], [0.01, 0.06, -0.01]]) / scale  # top face
    neg_normals = np.array([[0.0, 1, 0], [0.0, 1, 0]])
    pts = np.concatenate([pos_pts, neg_pts])
    normals = np.concatenate([pos_normals, neg_normals])
    n = len(pts)
    success = np.array([True, True, True, False, False])
    approach = np.zeros((n, 3))
    approach[:3] = [0.0, -1.0, 0.0]  # canonical -y = from above
    width = np.array([0.05, 0.05, 0.05, 0.0, 0.0])
    labels = GraspLabels(
        points=pts, normals=normals, success=success, approach=approach, baseline=-normals,
        width=width, width_bin=np.where(width > 0, 6, -1), free_angles=np.zeros(n, int),
        scale=scale,
    )  # fmt: skip
    res = check_labels(mesh, labels, n_positive=10, n_negative=10, rng=np.random.default_rng(0))
    assert res["positives_total"] == 3 and res["negatives_total"] == 2
    assert res["positives_held"] == 3, res
    # top-face negatives: w_max closing across 12 cm of height, fingers start inside the box
    assert res["negatives_failed"] == 2, res
    assert res["negative_reasons"] == {"collision_at_start": 2}


def test_hand_urdf_matches_gripper_boxes():
    g = PandaGripper()
    text = hand_urdf(g, PhysicsConfig())
    assert text.count("<link ") == 3 and text.count('type="prismatic"') == 2
    assert f'upper="{g.max_width / 2:.6f}"' in text


def test_invalid_inputs_raise(checker, box5):
    with pytest.raises(ValueError, match="decomposition"):
        PhysicsConfig(decomposition="meshlab")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="grasp_poses"):
        checker.check(box5, np.eye(4), np.zeros((2, 3, 3)), [0.05, 0.05])
    with pytest.raises(ValueError, match="rigid"):
        checker.check(box5, 2 * np.eye(4), top_grasp([0, 0, 0], 0.05), 0.05)
    with pytest.raises(ValueError, match="widths"):
        checker.check(box5, np.eye(4), top_grasp([0, 0, 0], 0.05), -1.0)


def test_serial_pool_path_matches_checker(checker, box5):
    job = PhysicsJob.from_mesh(
        box5, np.eye(4), top_grasp([-0.025, 0, 0], 0.05)[None], np.array([0.05])
    )
    (res,) = check_grasps_parallel([job], workers=1)
    assert res == checker.check(box5, np.eye(4), job.grasp_poses, job.widths)


def test_parallel_matches_serial(box5):
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.08, sections=48)
    jobs = [
        PhysicsJob.from_mesh(
            box5, np.eye(4),
            np.stack([top_grasp([-0.025, 0, 0], 0.05), top_grasp([-0.025, 0.1, 0], 0.05)]),
            np.array([0.05, 0.05]),
        ),
        PhysicsJob.from_mesh(cyl, np.eye(4), top_grasp([-0.02, 0, 0], 0.04)[None], np.array([0.04])),
    ]  # fmt: skip
    par = check_grasps_parallel(jobs, workers=2)
    ser = check_grasps_parallel(jobs, workers=1)
    assert par == ser
    assert [o.reason for o in par[0]] == ["held", "no_contact_after_close"]


def test_best_decomposition_is_the_tighter_one_and_scale_free(l_shape):
    decomposition._MEMORY_CACHE.clear()
    volumes = {
        name: sum(
            h.volume for h in convex_decomposition(l_shape, PhysicsConfig(decomposition=name))
        )
        for name in ("vhacd", "coacd", "best")
    }
    assert volumes["best"] == pytest.approx(min(volumes["vhacd"], volumes["coacd"]))
    # every method stays close to the true volume of the L (no fattened corner)
    for v in volumes.values():
        assert l_shape.volume * 0.95 < v < l_shape.volume * 1.15
    # one decomposition serves every scale: a scaled mesh gets the scaled parts (cache hit)
    before = decomposition._CACHE_STATS["memory"]
    big = l_shape.copy().apply_scale(3.0)
    parts = convex_decomposition(big, PhysicsConfig(decomposition="best"))
    assert decomposition._CACHE_STATS["memory"] == before + 1
    assert sum(h.volume for h in parts) == pytest.approx(27 * volumes["best"], rel=1e-6)
