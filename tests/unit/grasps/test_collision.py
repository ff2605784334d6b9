import fcl
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.geometry.sdf import SDFGrid
from scenegrasp.grasps.collision import CollisionWorld, boxes_collide


def _fcl_distance(mesh: trimesh.Trimesh, pose: np.ndarray, centre, half) -> float:
    """Exact reference: FCL distance between a box and the solid (0 when they intersect).

    FCL sees a mesh as a surface, so a box wholly inside the solid is caught by ``contains``.
    """
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(mesh.vertices, mesh.faces)
    bvh.endModel()
    obj = fcl.CollisionObject(bvh, fcl.Transform())
    box = fcl.CollisionObject(
        fcl.Box(*(2 * np.asarray(half))),
        fcl.Transform(pose[:3, :3], pose[:3, :3] @ centre + pose[:3, 3]),
    )
    req = fcl.CollisionRequest()
    if fcl.collide(obj, box, req, fcl.CollisionResult()):
        return 0.0
    if mesh.contains((pose[:3, :3] @ centre + pose[:3, 3])[None])[0]:
        return 0.0
    return fcl.distance(obj, box, fcl.DistanceRequest(), fcl.DistanceResult())


def test_box_test_agrees_with_fcl_and_is_conservative():
    mesh = trimesh.creation.torus(
        major_radius=0.1, minor_radius=0.03, major_sections=48, minor_sections=24
    )
    grid = SDFGrid.from_mesh(mesh, resolution=64)
    world = CollisionWorld().add_grid(grid)
    rng = np.random.default_rng(0)
    n = 400
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=1).as_matrix()
    poses[:, :3, 3] = rng.uniform(-0.16, 0.16, size=(n, 3))
    half = rng.uniform(0.002, 0.03, size=(n, 1, 3))
    boxes = np.concatenate([np.zeros((n, 1, 1, 3)), half[:, :, None]], axis=2)
    min_radius, margin = 1e-3, grid.error_bound
    ours = boxes_collide(world, poses, boxes, margin=margin, min_radius=min_radius)
    ref = np.array([_fcl_distance(mesh, poses[i], np.zeros(3), half[i, 0]) for i in range(n)])
    assert 0.15 < ours.mean() < 0.85, "test set should mix free and colliding boxes"
    # never misses a real collision
    assert np.all(ours[ref == 0.0])
    # a reported collision is at most the stated conservativeness away from the mesh
    assert np.all(ref[ours] <= min_radius + 2 * margin + 1e-6)


def test_half_space_obstacle():
    world = CollisionWorld().add_plane([0, 0, 1], 0.0)  # solid below z = 0
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 2, 3] = [0.05, 0.011, -0.2]
    boxes = np.array([[[0.0, 0.0, 0.0], [0.01, 0.01, 0.01]]])
    np.testing.assert_array_equal(
        boxes_collide(world, poses, boxes, min_radius=1e-4), [False, False, True]
    )
    poses[1, 2, 3] = 0.009
    assert boxes_collide(world, poses, boxes, min_radius=1e-4)[1]


def test_posed_grid_matches_transformed_points():
    mesh = trimesh.creation.box((0.1, 0.2, 0.3))
    grid = SDFGrid.from_mesh(mesh, resolution=32)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [10, 50, -30], degrees=True).as_matrix()
    pose[:3, 3] = [0.3, -0.1, 0.2]
    pts = np.random.default_rng(3).uniform(-0.3, 0.3, size=(100, 3))
    world = CollisionWorld().add_grid(grid, pose)
    np.testing.assert_allclose(world(pts @ pose[:3, :3].T + pose[:3, 3]), grid(pts), atol=1e-9)


def test_bad_box_shape():
    with pytest.raises(ValueError, match="boxes must be"):
        boxes_collide(CollisionWorld(), np.tile(np.eye(4), (2, 1, 1)), np.zeros((3, 2, 2, 3)))
