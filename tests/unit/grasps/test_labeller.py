import itertools
from dataclasses import replace

import fcl
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.grasps.collision import CollisionWorld, boxes_collide
from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig
from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.objects.canonical import MeshError

GRIPPER = PandaGripper()
# Light objects, no support plane: the geometric tests below are about contacts and collisions,
# not weight, and their meshes do not stand on their canonical base
CFG = LabellerConfig(n_points=768, n_approaches=12, mass_range=(0.01, 0.05), support_plane=False)


@pytest.fixture(scope="module")
def labeller():
    return DenseGraspLabeller(CFG)


def _side(labels, axis=2, tol=0.1):
    """Points whose normal is perpendicular to ``axis`` (side wall of a cylinder along it)."""
    return np.abs(labels.normals[:, axis]) < tol


def test_cylinder_side_width_is_diameter(labeller):
    r = 0.021
    cyl = trimesh.creation.cylinder(radius=r, height=0.15, sections=96)
    lab = labeller.label(cyl, [1.0], seed=0)[0]
    side = _side(lab)
    assert side.sum() > 300
    # a 96-gon's width across flats vs across corners differs by < 0.06 %
    np.testing.assert_allclose(lab.width[side], 2 * r, rtol=2e-3)
    assert lab.success[side].mean() > 0.97
    # caps: 15 cm across, more than the 8 cm opening
    assert not lab.success[~side].any()
    np.testing.assert_allclose(lab.width[~side], 0.15, rtol=1e-3)
    assert np.all(lab.width_bin[side] == GRIPPER.width_to_bin(2 * r))
    # baseline = -normal, approach perpendicular to it and unit length where graspable
    np.testing.assert_allclose(lab.baseline, -lab.normals, atol=1e-6)
    ok = lab.success
    np.testing.assert_allclose(np.linalg.norm(lab.approach[ok], axis=1), 1.0, atol=1e-6)
    assert np.abs(np.sum(lab.approach[ok] * lab.baseline[ok], axis=1)).max() < 1e-6


def test_cylinder_wider_than_gripper_is_not_graspable_across(labeller):
    cyl = trimesh.creation.cylinder(radius=0.045, height=0.06, sections=96)  # 9 cm > w_max
    lab = labeller.label(cyl, [1.0], seed=0)[0]
    side = _side(lab)
    np.testing.assert_allclose(lab.width[side], 0.09, rtol=2e-3)
    assert not lab.success[side].any()
    assert np.all(lab.width_bin[side] == -1)
    # but across the 6 cm height (the caps) it is
    assert lab.success[~side].mean() > 0.9


def test_box_widths_equal_its_dimensions(labeller):
    dims = np.array([0.03, 0.05, 0.2])
    lab = labeller.label(trimesh.creation.box(dims), [1.0], seed=1)[0]
    axis = np.argmax(np.abs(lab.normals), axis=1)
    for k in range(3):
        np.testing.assert_allclose(lab.width[axis == k], dims[k], atol=1e-6)
    assert lab.success[axis == 0].mean() > 0.95
    assert lab.success[axis == 1].mean() > 0.95
    assert not lab.success[axis == 2].any()


def test_grasp_blocked_by_palm_or_fingers_is_negative(labeller):
    # A 2 cm thick plate, 30 x 30 cm: thin enough to grasp across, but from the middle of a face
    # the fingers would have to reach 15 cm in from the rim: the hand hits the plate.
    plate = trimesh.creation.box((0.3, 0.02, 0.3))
    lab = labeller.label(plate, [1.0], seed=2)[0]
    face = np.abs(lab.normals[:, 1]) > 0.9
    centre = face & (np.abs(lab.points[:, 0]) < 0.08) & (np.abs(lab.points[:, 2]) < 0.08)
    assert centre.sum() > 20
    np.testing.assert_allclose(lab.width[face], 0.02, atol=1e-6)  # the contact test passes...
    assert not lab.success[centre].any()  # ...and the collision test rejects them
    # close to the rim the fingers fit over the edge (the pad centre is 1 cm from the fingertip)
    rim = face & (np.abs(lab.points[:, 0]) > 0.146)
    assert lab.success[rim].mean() > 0.9
    # and the only free approaches there come from outside the plate
    outward = np.sign(lab.points[rim, 0])
    assert np.all(-lab.approach[rim & lab.success, 0] * outward[lab.success[rim]] > 0.5)


def test_positive_grasps_are_collision_free_in_fcl(labeller):
    """Independent check: FCL, exact mesh-box tests, agrees the labelled positives are free."""
    mug = trimesh.boolean.union(
        [
            trimesh.boolean.difference(
                [
                    trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64),
                    trimesh.creation.cylinder(
                        radius=0.034, height=0.1, sections=64
                    ).apply_translation((0, 0, 0.01)),
                ],
                engine="manifold",
            ),
            trimesh.creation.torus(0.025, 0.006)
            .apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
            .apply_translation((0.062, 0, 0)),
        ],
        engine="manifold",
    )
    lab = labeller.label(mug, [1.0], seed=3)[0]
    assert 0.05 < lab.graspable_fraction < 0.95
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mug.vertices), len(mug.faces))
    bvh.addSubModel(mug.vertices, mug.faces)
    bvh.endModel()
    obj = fcl.CollisionObject(bvh, fcl.Transform())
    pos = np.nonzero(lab.success)[0][:120]
    poses = grasp_pose(lab.points[pos], lab.approach[pos], lab.baseline[pos], lab.width[pos])
    opening = np.minimum(lab.width[pos] + CFG.open_margin, GRIPPER.max_width)
    boxes = GRIPPER.collision_boxes(opening)
    for pose, bx in zip(poses, boxes, strict=True):
        for centre, half in bx:
            o = fcl.CollisionObject(
                fcl.Box(*(2 * half)),
                fcl.Transform(pose[:3, :3], pose[:3, :3] @ centre + pose[:3, 3]),
            )
            assert not fcl.collide(obj, o, fcl.CollisionRequest(), fcl.CollisionResult())


def test_labels_are_equivariant_under_rigid_transform(labeller):
    box = trimesh.creation.box((0.04, 0.06, 0.12))
    cyl = trimesh.creation.cylinder(radius=0.025, height=0.1, sections=64)
    cyl.apply_translation((0.01, 0.005, 0.11))  # off-centre: fewer exact ties between runs
    mesh = trimesh.boolean.union([box, cyl], engine="manifold")
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("zyx", [33, -71, 12], degrees=True).as_matrix()
    pose[:3, 3] = [0.3, -0.2, 0.05]
    moved = mesh.copy().apply_transform(pose)
    rot = pose[:3, :3]
    a = labeller.label(mesh, [1.0], seed=4)[0]
    # gravity is part of the object frame: it moves with the mesh
    moved_labeller = DenseGraspLabeller(replace(CFG, up=tuple(rot @ np.array(CFG.up))))
    b = moved_labeller.label(moved, [1.0], seed=4)[0]
    np.testing.assert_allclose(b.points, a.points @ rot.T + pose[:3, 3], atol=1e-9)
    np.testing.assert_allclose(b.normals, a.normals @ rot.T, atol=1e-9)
    np.testing.assert_allclose(b.width, a.width, atol=1e-9)
    # collision tests run on grids aligned with each frame and the approach angles are sampled
    # from a frame-dependent start: allow a few boundary cases and near-ties to differ
    assert np.mean(a.success == b.success) > 0.97
    assert np.mean(np.abs(a.free_angles - b.free_angles) <= 1) > 0.9
    # b's approaches, brought back into a's frame, are collision-free there: the labels of the
    # moved mesh are valid labels of the original (the chosen angle itself may differ on ties)
    both = np.nonzero(a.success & b.success)[0]
    approach_in_a = b.approach[both] @ rot
    poses = grasp_pose(a.points[both], approach_in_a, a.baseline[both], a.width[both])
    prepared = labeller.prepare(mesh, seed=4)
    world = CollisionWorld().add_grid(prepared.sdf)
    boxes = GRIPPER.collision_boxes(
        np.minimum(a.width[both] + CFG.open_margin, GRIPPER.max_width), CFG.approach_backoff
    )
    hit = boxes_collide(world, poses, boxes, margin=world.error_bound, min_radius=1e-3)
    assert hit.mean() < 0.03


def test_graspable_fraction_of_a_bottle_falls_with_scale(labeller):
    # canonical bottle: wide body, shoulder, narrow neck (unit bbox diagonal, y up)
    profile = np.array(
        [
            [0, -0.38],
            [0.14, -0.38],
            [0.15, -0.36],
            [0.15, 0.08],
            [0.06, 0.22],
            [0.05, 0.38],
            [0, 0.38],
        ]
    )
    bottle = trimesh.creation.revolve(profile[:, [0, 1]], sections=64)
    bottle.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z -> y
    bottle.apply_scale(1.0 / np.linalg.norm(bottle.extents))
    prepared = labeller.prepare(bottle, seed=5)
    scales = [0.1, 0.15, 0.2, 0.3, 0.45, 0.6]
    fractions = [labeller.label_scale(prepared, s).graspable_fraction for s in scales]
    assert all(f1 >= f2 for f1, f2 in itertools.pairwise(fractions)), fractions
    assert fractions[0] > 0.6 and fractions[-1] < 0.15, fractions
    # at a large scale only the neck remains graspable, the body is too wide
    big = labeller.label_scale(prepared, 0.5)
    body = _side(big, axis=1) & (np.abs(big.points[:, 1]) < 0.05)
    neck = _side(big, axis=1) & (big.points[:, 1] > 0.26)
    assert not big.success[body].any() and big.success[neck].mean() > 0.5


def test_table_obstacle_blocks_approaches_from_below(labeller):
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.1, sections=64)
    table = CollisionWorld().add_plane([0, 0, 1], -0.05)  # the cylinder stands on z = -0.05
    free = labeller.label(cyl, [1.0], seed=6)[0]
    on_table = labeller.label(cyl, [1.0], seed=6, obstacles=table)[0]
    assert on_table.free_angles.sum() < free.free_angles.sum()
    ok = on_table.success
    # no approach that would push the hand through the table
    assert np.all(on_table.approach[ok, 2] < 0.5)


def test_bad_inputs(labeller):
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.1)
    with pytest.raises(ValueError, match="positive"):
        labeller.label(cyl, [0.2, 0.0])
    with pytest.raises(ValueError, match="positive"):
        labeller.label(cyl, [-1.0])
    open_mesh = cyl.copy()
    open_mesh.update_faces(np.arange(len(cyl.faces) - 2))
    with pytest.raises(MeshError, match="watertight"):
        labeller.label(open_mesh, [1.0])
    with pytest.raises(ValueError, match="n_points"):
        LabellerConfig(n_points=0)
    with pytest.raises(TypeError, match="Trimesh"):
        labeller.label("mesh.obj", [1.0])


def test_deterministic_given_seed(labeller):
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.1)
    a = labeller.label(cyl, [1.0], seed=7)[0]
    b = labeller.label(cyl, [1.0], seed=7)[0]
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.success, b.success)
    np.testing.assert_array_equal(a.approach, b.approach)


def test_heavy_bar_is_only_graspable_near_its_centre_of_mass():
    """A 40 cm bar of 3 x 3 cm, lying along x (y up), gripped across z: the weight's moment about
    the closing axis (and the moment to turn it) grows with the distance d from the centre;
    torsional friction of the pads (2 * 2/3 * mu * F * a) holds it only up to a d_max."""
    bar = trimesh.creation.box((0.4, 0.03, 0.03))
    cfg = LabellerConfig(n_points=1500, n_approaches=12, support_plane=False)  # weight only
    lab = DenseGraspLabeller(cfg).label(bar, [1.0], seed=8)[0]
    mass = cfg.object_density * 0.4 * 0.03 * 0.03
    limit = 2 * (2 / 3) * cfg.friction * cfg.grasp_force * GRIPPER.pad_size / 2
    # safety * m g d + m d^2 alpha = limit
    qa, qb = mass * cfg.angular_acceleration, cfg.moment_safety_factor * mass * 9.81
    d_max = (-qb + np.sqrt(qb**2 + 4 * qa * limit)) / (2 * qa)
    side = np.abs(lab.normals[:, 2]) > 0.9
    x = np.abs(lab.points[:, 0])
    assert 0.03 < d_max < 0.15
    assert lab.success[side & (x < d_max - 0.02)].mean() > 0.95
    assert not lab.success[side & (x > d_max + 0.02)].any()
    # the same bar made of foam is graspable all along
    light = DenseGraspLabeller(replace(cfg, object_density=20.0)).label(bar, [1.0], seed=8)[0]
    assert light.success[side & (x < 0.17)].mean() > 0.95
    with pytest.raises(ValueError, match="mass_range"):
        LabellerConfig(mass_range=(1.0, 0.5))


def test_best_angle_is_always_one_of_the_tested_free_angles():
    """Even runs and fully free circles must not return an untested in-between direction."""
    from scenegrasp.grasps.labeller import _best_angles, _perpendicular_basis

    k = 8
    angles = 2 * np.pi * np.arange(k) / k
    free = np.array([
        [True] * k,                                            # fully free
        [False, True, True, False, False, False, False, False],  # even run of 2
        [False, True, True, True, False, False, False, False],   # odd run of 3
    ])  # fmt: skip
    baseline = np.tile([0.0, 0.0, 1.0], (3, 1))
    e1, e2 = _perpendicular_basis(baseline)
    points = np.array([[0.3, 0.1, 0.0], [0.2, -0.4, 0.0], [0.1, 0.1, 0.0]])
    theta = _best_angles(free, angles, e1, e2, baseline, -points)
    index = np.round(theta / (2 * np.pi / k)).astype(int) % k
    np.testing.assert_allclose(theta, angles[index], atol=1e-12)
    assert free[np.arange(3), index].all()
    assert index[2] == 2  # an odd run's centre


def test_support_plane_on_a_standing_can():
    """A y-up can on its support: no labelled approach comes from under it (the unsupported
    labels send the lower half's hand up through where the table is), the fingers do not reach
    below the base, and the top of the side keeps its approach from above."""
    can = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64)
    can.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z -> y
    alone = DenseGraspLabeller(replace(CFG, approach_preference="centroid"))
    old = alone.label(can, [1.0], seed=3)[0]
    standing = DenseGraspLabeller(replace(CFG, support_plane=True)).label(can, [1.0], seed=3)[0]
    y_old, y_new = old.points[:, 1], standing.points[:, 1]
    side_old = _side(old, axis=1) & old.success
    side_new = _side(standing, axis=1) & standing.success
    assert np.all(old.approach[side_old & (y_old < -0.03), 1] > 0.95)
    assert side_new.sum() > 300 and np.all(standing.approach[side_new, 1] < 0.05)
    # a pad is 2 cm wide: the side within a centimetre of the base cannot be gripped any more
    assert not standing.success[_side(standing, axis=1) & (y_new < -0.041)].any()
    assert np.all(standing.approach[side_new & (y_new > 0.03), 1] < -0.95)
    with pytest.raises(ValueError, match="approach_preference"):
        LabellerConfig(approach_preference="sideways")


def test_top_down_tie_break_prefers_the_hand_from_above():
    from scenegrasp.grasps.labeller import _best_angles, _perpendicular_basis

    k = 8
    angles = 2 * np.pi * np.arange(k) / k
    baseline = np.tile([1.0, 0.0, 0.0], (2, 1))  # horizontal closing, y up
    e1, e2 = _perpendicular_basis(baseline)
    free = np.ones((2, k), dtype=bool)
    down = np.tile([0.0, -1.0, 0.0], (2, 1))
    theta = _best_angles(free, angles, e1, e2, baseline, down)
    approach = np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2
    np.testing.assert_allclose(approach, down, atol=1e-9)


def test_the_collision_field_follows_thin_walls_when_asked():
    plate = trimesh.creation.box(extents=(1.0, 0.02, 0.5))  # a 2 % wall across a unit object
    widths = np.full(100, 0.02)
    off = DenseGraspLabeller(replace(CFG, sdf_resolution=48))
    assert off.sdf_resolution_for(plate, widths) == 48
    on = DenseGraspLabeller(replace(CFG, sdf_resolution=48, sdf_cells_per_wall=3.0))
    assert on.sdf_resolution_for(plate, widths) == 150  # 3 cells across 0.02 of a unit side
    capped = DenseGraspLabeller(replace(CFG, sdf_resolution=48, sdf_cells_per_wall=3.0,
                                        sdf_resolution_max=100))  # fmt: skip
    assert capped.sdf_resolution_for(plate, widths) == 100
    assert on.sdf_resolution_for(plate, np.zeros(0)) == 48  # no antipodal pair: the base
    thick = trimesh.creation.box(extents=(1.0, 0.5, 0.5))
    assert on.sdf_resolution_for(thick, np.full(10, 0.5)) == 48  # never below the base
    prepared = on.prepare(plate, seed=0)
    assert prepared.sdf.spacing == pytest.approx(1.0 / 150, rel=0.1)
    with pytest.raises(ValueError, match=r"labeller\.sdf_cells_per_wall must be a number >= 0"):
        LabellerConfig(sdf_cells_per_wall=-1)
