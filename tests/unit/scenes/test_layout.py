"""Scene layouts: objects rest on the table, do not overlap, cameras look at them; scene grasps."""

from __future__ import annotations

import math

import fcl
import numpy as np
import pytest
import trimesh

from scenegrasp.config import ConfigError, dataclass_from_config
from scenegrasp.geometry.camera import Intrinsics
from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.objects.object_set import ObjectSet
from scenegrasp.scenes.grasps import SceneGraspConfig, SceneGraspLabeller, SceneGrasps
from scenegrasp.scenes.layout import (
    CameraSamplingConfig,
    LayoutConfig,
    ObjectPool,
    sample_camera,
    sample_layout,
)

K = Intrinsics(144.4, 144.4, 79.5, 59.5, 160, 120)
CROWDED = LayoutConfig(n_objects=(4, 6), n_distractors=(0, 0), placement_extent=(0.35, 0.3),
                       upright_probability=0.5, always_upright=())  # fmt: skip


@pytest.fixture(scope="module")
def pool(tiny_object_set) -> ObjectPool:
    return ObjectPool(ObjectSet(tiny_object_set), "train")


def _posed_mesh(pool: ObjectPool, obj) -> trimesh.Trimesh:
    mesh = pool.mesh(obj.entry).copy()
    mesh.apply_transform(obj.world_pose())
    return mesh


def test_objects_rest_on_the_table_within_its_extent(pool):
    for seed in range(6):
        layout = sample_layout(pool, CROWDED, np.random.default_rng(seed))
        assert layout.objects
        for obj in layout.objects:
            R = obj.rotation
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
            assert np.linalg.det(R) == pytest.approx(1.0)
            verts = _posed_mesh(pool, obj).vertices
            assert verts[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # touches, does not sink
            assert np.all(np.abs(verts[:, :2]) <= np.asarray(CROWDED.table_size) / 2 + 1e-9)
            if obj.upright:  # canonical y is world z
                np.testing.assert_allclose(R[:, 1], [0.0, 0.0, 1.0], atol=1e-9)


def test_objects_do_not_interpenetrate(pool):
    """Independent check on the full meshes (the layout uses convex hulls + FCL distance)."""
    for seed in range(6):
        layout = sample_layout(pool, CROWDED, np.random.default_rng(seed))
        manager = trimesh.collision.CollisionManager()
        for obj in layout.objects:
            manager.add_object(str(obj.inst_id), _posed_mesh(pool, obj))
        assert not manager.in_collision_internal(), f"seed {seed}: objects overlap"
        assert len(layout.objects) + len(layout.dropped) >= CROWDED.n_objects[0]


def test_layout_is_reproducible_and_ids_are_one_based(pool):
    a = sample_layout(pool, LayoutConfig(), np.random.default_rng(3))
    b = sample_layout(pool, LayoutConfig(), np.random.default_rng(3))
    assert [o.model_id for o in a.objects] == [o.model_id for o in b.objects]
    for oa, ob in zip(a.objects, b.objects, strict=True):
        np.testing.assert_array_equal(oa.world_pose(), ob.world_pose())
    assert [o.inst_id for o in a.objects] == list(range(1, len(a.objects) + 1))


def test_labelled_objects_take_the_scale_of_their_label_file(pool):
    layout = sample_layout(pool, LayoutConfig(), np.random.default_rng(0))
    for obj in layout.objects:
        labels = ObjectSet.load_labels(obj.entry.item, obj.scale_index)
        assert obj.scale == pytest.approx(labels.scale)


def test_camera_looks_at_the_objects_from_the_configured_range(pool):
    cfg = CameraSamplingConfig(distance=(0.5, 0.7), elevation_deg=(30.0, 60.0), roll_deg=0.0,
                               target_jitter=0.0)  # fmt: skip
    for seed in range(8):
        rng = np.random.default_rng(seed)
        layout = sample_layout(pool, LayoutConfig(), rng)
        camera = sample_camera(layout, K, cfg, rng)
        target = layout.centroid()
        target[2] = 0.5 * np.mean([o.translation[2] for o in layout.objects])
        offset = camera.position - target
        assert 0.5 - 1e-9 <= np.linalg.norm(offset) <= 0.7 + 1e-9
        elevation = math.degrees(math.asin(offset[2] / np.linalg.norm(offset)))
        assert 30.0 - 1e-6 <= elevation <= 60.0 + 1e-6
        uv, z = camera.project(target[None])
        assert z[0] > 0 and np.allclose(uv[0], [K.cx, K.cy], atol=1e-6)  # target at the centre
        # image "up" is world up: the camera's y axis (down in the image) points downwards
        assert camera.rotation[:, 1][2] < 0


def test_layout_config_errors_are_named():
    with pytest.raises(ConfigError, match="n_objects"):
        LayoutConfig(n_objects=(3, 1))
    with pytest.raises(ConfigError, match="placement_extent"):
        LayoutConfig(placement_extent=(2.0, 2.0))
    with pytest.raises(ConfigError, match=r"unknown fields.*n_object"):
        dataclass_from_config(LayoutConfig, {"n_object": [1, 2]}, "scenes.layout")
    with pytest.raises(ConfigError, match="elevation"):
        CameraSamplingConfig(elevation_deg=(10.0, 120.0))


# ------------------------------------------------------------------------------ scene grasps
def _fcl_gripper_hits(pose: np.ndarray, width: float, obstacles: list[fcl.CollisionObject],
                      open_margin: float, backoff: float, inflate: float = 0.0) -> bool:  # fmt: skip
    """Independent reference: FCL boxes of the open gripper (and its approach path) vs obstacles,
    each box grown by ``inflate`` on every side."""
    grip = PandaGripper()
    boxes = grip.collision_boxes(min(width + open_margin, grip.max_width), backoff=backoff)
    for centre, half in boxes:
        half = half + inflate
        tf = pose @ np.block([[np.eye(3), centre[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
        box = fcl.CollisionObject(fcl.Box(*(2 * half)), fcl.Transform(tf[:3, :3], tf[:3, 3]))
        for obstacle in obstacles:
            if fcl.collide(box, obstacle, fcl.CollisionRequest(), fcl.CollisionResult()):
                return True
    return False


def _label_pose(obj, labels, k: int) -> np.ndarray:
    """World-frame pose of label point ``k`` (the scene filter's input, recomputed here)."""
    R, t, s = obj.rotation, obj.translation, labels.scale
    return grasp_pose(t + R @ (s * labels.points[k]), R @ labels.approach[k],
                      R @ labels.baseline[k], labels.width[k])  # fmt: skip


def _obstacles(pool, layout, index) -> list[fcl.CollisionObject]:
    table = fcl.CollisionObject(fcl.Box(10.0, 10.0, 1.0), fcl.Transform(np.array([0, 0, -0.5])))
    out = [table]
    for j, obj in enumerate(layout.objects):
        if j == index:
            continue
        mesh = _posed_mesh(pool, obj)
        bvh = fcl.BVHModel()
        bvh.beginModel(len(mesh.vertices), len(mesh.faces))
        bvh.addSubModel(mesh.vertices, mesh.faces)
        bvh.endModel()
        out.append(fcl.CollisionObject(bvh, fcl.Transform()))
    return out


def test_scene_grasps_are_free_of_table_and_neighbours_by_an_independent_check(pool):
    labeller = SceneGraspLabeller(pool, SceneGraspConfig(sdf_resolution=32))
    kept_checked = removed_checked = removed_colliding = 0
    for seed in range(4):
        layout = sample_layout(pool, CROWDED, np.random.default_rng(seed))
        for i, obj in enumerate(layout.objects):
            labels = ObjectSet.load_labels(obj.entry.item, obj.scale_index)
            lab = labels.meta["labeller"]
            kept = labeller.object_grasps(layout, i)
            obstacles = _obstacles(pool, layout, i)
            for pose, width in zip(kept.get("poses", [])[:15], kept.get("widths", [])[:15]):
                assert not _fcl_gripper_hits(pose, width, obstacles, lab["open_margin"],
                                             lab["approach_backoff"])  # fmt: skip
                kept_checked += 1
            # a removed grasp comes within the clearance (+ the grids' error and the box test's
            # leaf size) of an obstacle: FCL with boxes grown by that much must agree
            positives = np.nonzero(labels.success)[0]
            removed = np.setdiff1d(positives, kept.get("point_index", []))[:15]
            slack = (lab["clearance"] + labeller._world(layout, i).error_bound
                     + lab["collision_tolerance"] + 1e-4)  # fmt: skip
            for k in removed:
                pose = _label_pose(obj, labels, k)
                removed_colliding += _fcl_gripper_hits(pose, labels.width[k], obstacles,
                                                       lab["open_margin"],
                                                       lab["approach_backoff"], slack)  # fmt: skip
                removed_checked += 1
    assert kept_checked > 20 and removed_checked > 5  # the table removes grasps from below
    assert removed_colliding == removed_checked


def test_scene_grasps_in_camera_frame_match_world_frame(pool):
    rng = np.random.default_rng(1)
    layout = sample_layout(pool, LayoutConfig(n_distractors=(0, 0)), rng)
    camera = sample_camera(layout, K, CameraSamplingConfig(), rng)
    labeller = SceneGraspLabeller(pool)
    grasps = labeller(layout, camera.world_to_cam)
    assert len(grasps.poses) > 0
    for inst in np.unique(grasps.inst_ids):
        index = [o.inst_id for o in layout.objects].index(int(inst))
        world = labeller.object_grasps(layout, index)
        sel = grasps.of_instance(int(inst))
        np.testing.assert_allclose(camera.cam_to_world @ grasps.poses[sel], world["poses"],
                                   atol=1e-9)  # fmt: skip
        np.testing.assert_allclose(camera.camera_to_world(grasps.contacts[sel]), world["contacts"],
                                   atol=1e-9)  # fmt: skip
        for pose in grasps.poses[sel][:5]:
            np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-9)


def test_scene_grasp_file_round_trip_and_errors(tmp_path, pool):
    rng = np.random.default_rng(2)
    layout = sample_layout(pool, LayoutConfig(), rng)
    grasps = SceneGraspLabeller(pool)(layout, np.eye(4))
    path = tmp_path / "0000_grasps.npz"
    grasps.save(path)
    back = SceneGrasps.load(path)
    np.testing.assert_allclose(back.poses, grasps.poses, atol=1e-6)
    np.testing.assert_array_equal(back.inst_ids, grasps.inst_ids)
    assert back.meta["instances"] == grasps.meta["instances"]
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="corrupt"):
        SceneGrasps.load(path)
    with pytest.raises(FileNotFoundError, match="missing_grasps"):
        SceneGrasps.load(tmp_path / "missing_grasps.npz")


def test_grids_of_pairs_are_only_built_for_neighbours(pool):
    layout = sample_layout(pool, CROWDED, np.random.default_rng(0))
    labeller = SceneGraspLabeller(pool, SceneGraspConfig(reach=1e-6))
    for i, a in enumerate(layout.objects):
        world = labeller._world(layout, i)
        expected = sum(
            np.linalg.norm(a.translation - b.translation) < (a.scale + b.scale) / 2 + 1e-6
            for j, b in enumerate(layout.objects) if j != i
        )  # fmt: skip
        assert len(world.grids) == expected and len(world.planes) == 1
