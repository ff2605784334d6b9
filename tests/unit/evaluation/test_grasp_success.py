"""Analytic grasp success (hand-built scenes, FCL cross-check), coverage and the curve by hand."""

from __future__ import annotations

import math

import fcl
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.evaluation.grasp_success import (
    GraspSet,
    GraspSuccessCoverage,
    ObjectGeometryCache,
    SceneGeometry,
    SceneObject,
    bench_grasp_check,
    check_grasps,
    coverage,
    curve_area,
    evaluate_pooled,
    fit_table_plane,
    random_surface_grasps,
    success_at_coverage,
    success_coverage_curve,
)
from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.nocs.frame import NocsFrame, NocsInstance
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.procedural import generate_object

R, H = 0.03, 0.12  # the cylinder: radius, height (stands on the table z = 0)
TABLE = (0.0, 0.0, 1.0, 0.0)
ALONG_Y, ALONG_X, DOWN = np.array([0, 1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, -1.0])


def _placed(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = x, y, z
    return pose


def _cylinder(inst: int = 1, x: float = 0.0, y: float = 0.0) -> SceneObject:
    mesh = trimesh.creation.cylinder(radius=R, height=H, sections=96)
    return SceneObject.from_mesh(inst, "can", mesh, _placed(x, y, H / 2))


@pytest.fixture(scope="module")
def cylinder() -> SceneObject:
    return _cylinder()


@pytest.fixture(scope="module")
def scene(cylinder) -> SceneGeometry:
    return SceneGeometry([cylinder], TABLE)


def lateral(width: float, z: float = H / 2, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """(1, 4, 4) horizontal grasp (approach +y, closing +x) centred on (x, y, z)."""
    return grasp_pose(np.array([x - width / 2, y, z]), ALONG_Y, ALONG_X, width)[None]


def _check(scene: SceneGeometry, poses: np.ndarray, width: float, **kw):
    return check_grasps(scene, poses, np.full(len(poses), width), **kw)


# ------------------------------------------------------------------------ analytic cases
def test_cylinder_gripped_across_its_diameter_succeeds(scene):
    c = _check(scene, lateral(2 * R), 2 * R)
    assert c.collision_free[0] and c.contact[0] and c.in_cone[0] and c.success[0]
    assert c.inst_id[0] == 1 and c.assigned_inst[0] == 1
    np.testing.assert_allclose(c.contacts[0], [[-R, 0, H / 2], [R, 0, H / 2]], atol=2e-4)
    # the same grasp approached from above, at the cylinder's top rim, also succeeds
    top = grasp_pose(np.array([-R, 0.0, H - 0.03]), DOWN, ALONG_X, 2 * R)[None]
    assert _check(scene, top, 2 * R).success[0]


def test_width_below_the_diameter_fails_by_collision(scene):
    width = 2 * R - 0.025  # opened to width + 2 cm = 5.5 cm < 6 cm diameter
    c = _check(scene, lateral(width), width)
    assert not c.collision_free[0] and not c.success[0]
    # opened just wider than the diameter it is free again
    assert _check(scene, lateral(2 * R - 0.015), 2 * R - 0.015).collision_free[0]


def test_fingers_through_the_object_fail(scene):
    # from above, pads' midpoint at the cylinder's centre: the fingers are inside the object
    pose = grasp_pose(np.array([-0.01, 0.0, H / 2]), DOWN, ALONG_X, 0.02)[None]
    c = _check(scene, pose, 0.02)
    assert not c.collision_free[0] and not c.success[0]
    assert not c.contact[0]  # the pads start inside the solid: no surface within their travel


def test_grasps_below_the_table_fail(cylinder, scene):
    under = _check(scene, lateral(2 * R, z=-0.05), 2 * R)
    assert not under.collision_free[0] and not under.contact[0] and not under.success[0]
    # near the bottom: the pads hold the cylinder but the fingers dip into the table
    low = lateral(2 * R, z=0.004)
    c = _check(scene, low, 2 * R)
    assert c.contact[0] and c.in_cone[0] and not c.collision_free[0] and not c.success[0]
    assert _check(SceneGeometry([cylinder], None), low, 2 * R).success[0]  # no table: fine


@pytest.fixture(scope="module")
def sphere_scene() -> SceneGeometry:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=R)
    return SceneGeometry([SceneObject.from_mesh(1, "bottle", mesh, _placed(z=0.2))], TABLE)


@pytest.mark.parametrize("offset", [0.3, 0.6])
def test_off_centre_sphere_grasp_leaves_the_friction_cone(sphere_scene, offset):
    """Closing line at distance h from the centre: the normals make asin(h / r) with it."""
    h = offset * R
    half = math.sqrt(R**2 - h**2)
    # offset sideways (along the grasp's y = a x b = -z): fingers stay clear of the sphere
    pose = grasp_pose(np.array([-half, 0.0, 0.2 - h]), ALONG_Y, ALONG_X, 2 * half)[None]
    angle = math.asin(offset)  # 17.5 deg and 36.9 deg
    c = _check(sphere_scene, pose, 2 * half)
    assert c.collision_free[0] and c.contact[0]
    np.testing.assert_allclose(c.contacts[0, :, 0], [-half, half], atol=3e-4)
    assert c.in_cone[0] == (math.tan(angle) <= 0.5) == c.success[0]
    # the cone test flips where mu passes tan(angle) (margin for the facets' normals)
    assert not _check(sphere_scene, pose, 2 * half, friction=math.tan(angle - 0.06)).in_cone[0]
    assert _check(sphere_scene, pose, 2 * half, friction=math.tan(angle + 0.06)).in_cone[0]


def _wedge(angle: float) -> trimesh.Trimesh:
    """A prism: face x = -0.02 vertical, the opposite face tilted by ``angle`` from vertical
    (its normal makes ``angle`` with +x); 5 cm tall (z in [0, 0.05]), 6 cm deep (y)."""
    top = 0.02 + 0.05 * math.tan(angle)
    xz = [(-0.02, 0.0), (-0.02, 0.05), (0.02, 0.0), (top, 0.05)]
    return trimesh.convex.convex_hull([(x, y, z) for x, z in xz for y in (-0.03, 0.03)])


@pytest.mark.parametrize("degrees", [15.0, 35.0])
def test_each_contact_has_its_own_friction_cone(degrees):
    """Only one contact is slanted; turning the hand 180 deg about its approach swaps the pads."""
    angle = math.radians(degrees)
    wedge = SceneGeometry([SceneObject.from_mesh(1, "camera", _wedge(angle))], None)
    width = 0.04 + 0.025 * math.tan(angle)  # across at z = 2.5 cm
    pose = grasp_pose(np.array([-0.02, 0.0, 0.025]), ALONG_Y, ALONG_X, width)[None]
    flipped = pose @ np.diag([-1.0, -1.0, 1.0, 1.0])
    for p in (pose, flipped):
        c = _check(wedge, p, width)
        assert c.collision_free[0] and c.contact[0]
        assert c.in_cone[0] == (degrees < math.degrees(math.atan(0.5)))


def test_pads_travel_only_to_the_centre(scene):
    """A slab right of the centre: the +x pad reaches it, the -x pad meets nothing before the
    fingers meet, so there is no contact."""
    slab = SceneGeometry([_slab(1, 0.015, 0.01)], None)
    c = _check(slab, lateral(0.06, z=0.05), 0.06)
    assert c.collision_free[0] and not c.contact[0]
    np.testing.assert_allclose(c.contacts[0, 1, 0], 0.02, atol=2e-4)
    assert np.isnan(c.contacts[0, 0]).all()


def test_grasp_beside_the_object_has_no_contact(scene):
    c = _check(scene, lateral(0.04, x=0.15), 0.04)
    assert c.collision_free[0] and not c.contact[0] and not c.success[0]
    assert c.inst_id[0] == -1 and c.assigned_inst[0] == 1  # assigned to the nearest object
    assert np.isnan(c.contacts[0]).all()


def _slab(inst: int, x: float, thickness: float) -> SceneObject:
    mesh = trimesh.creation.box(extents=(thickness, 0.06, 0.1))
    return SceneObject.from_mesh(inst, "laptop", mesh, _placed(x=x, z=0.05))


def test_closing_on_one_object_while_touching_another_fails(cylinder):
    # B occupies x in [0.045, 0.065]: the +x finger (x in [0.04, 0.06]) runs into it
    two = SceneGeometry([cylinder, _slab(2, 0.055, 0.02)], TABLE)
    c = _check(two, lateral(2 * R), 2 * R)
    assert c.contact[0] and c.in_cone[0] and c.inst_id[0] == 1
    assert not c.collision_free[0] and not c.success[0]
    # a thin plate between the cylinder and the +x pad: the pads touch two objects
    between = SceneGeometry([cylinder, _slab(2, 0.035, 0.004)], TABLE)
    c = _check(between, lateral(2 * R), 2 * R)
    assert c.collision_free[0] and not c.contact[0] and c.inst_id[0] == -1
    np.testing.assert_allclose(c.contacts[0, 1, 0], 0.037, atol=2e-4)  # the plate's face


def test_wide_widths_open_to_w_max_only(scene):
    # width 7 cm + 2 cm is capped at 8 cm: the pads start at +-4 cm
    c = _check(scene, lateral(0.07), 0.07)
    np.testing.assert_allclose(c.contacts[0, :, 0], [-R, R], atol=2e-4)
    assert c.success[0]
    # so an 8.5 cm box does not fit, whatever the predicted width
    box = SceneGeometry([_slab(1, 0.0, 0.085)], None)
    assert not _check(box, lateral(0.07, z=0.05), 0.07).collision_free[0]


def test_invalid_inputs_are_rejected(scene):
    with pytest.raises(ValueError, match="poses"):
        check_grasps(scene, np.eye(4), [0.01])
    with pytest.raises(ValueError, match="widths"):
        check_grasps(scene, lateral(0.05), [-0.01])
    assert len(check_grasps(scene, np.zeros((0, 4, 4)), np.zeros(0))) == 0


# ------------------------------------------------------------------------ FCL cross-check
def _fcl_hits(pose, open_w, meshes, grow: float) -> bool:
    """Reference: FCL boxes (grown by ``grow`` per side) vs the meshes, containment, table."""
    for centre, half in PandaGripper().collision_boxes(open_w):
        half = half + grow
        tf = pose @ _placed(*centre)
        corners = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * half
        if np.any((corners @ tf[:3, :3].T + tf[:3, 3])[:, 2] < 0.0):
            return True
        box = fcl.CollisionObject(fcl.Box(*(2 * half)), fcl.Transform(tf[:3, :3], tf[:3, 3]))
        for mesh, bvh in meshes:
            if fcl.collide(box, bvh, fcl.CollisionRequest(), fcl.CollisionResult()):
                return True
            if mesh.contains(tf[None, :3, 3])[0]:  # FCL meshes are surfaces: a box inside
                return True
    return False


def test_collision_test_agrees_with_fcl_on_random_grasps():
    mug = generate_object("mug", 3).apply_scale(0.15)  # canonical y up
    y_up_to_z_up = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])
    mug_pose = _placed(0.08, 0.02, -mug.bounds[0, 1]) @ y_up_to_z_up
    objects = [_cylinder(1, x=-0.08), SceneObject.from_mesh(2, "mug", mug, mug_pose)]
    scene = SceneGeometry(objects, TABLE)
    rng = np.random.default_rng(0)
    near, near_w = random_surface_grasps(scene, 200, rng)  # on the surfaces, from above
    far = np.tile(np.eye(4), (200, 1, 1))  # anywhere around, any orientation
    far[:, :3, :3] = Rotation.random(200, random_state=1).as_matrix()
    far[:, :3, 3] = rng.uniform([-0.25, -0.2, 0.0], [0.25, 0.2, 0.3], size=(200, 3))
    poses = np.concatenate([near, far])
    widths = np.concatenate([near_w, rng.uniform(0.0, 0.08, 200)])
    tol = 1e-3
    hit = ~check_grasps(scene, poses, widths, collision_tolerance=tol).collision_free
    meshes = []
    for obj in objects:
        bvh = fcl.BVHModel()
        bvh.beginModel(len(obj.mesh.vertices), len(obj.mesh.faces))
        bvh.addSubModel(obj.mesh.vertices, obj.mesh.faces)
        bvh.endModel()
        meshes.append((obj.mesh, fcl.CollisionObject(bvh, fcl.Transform())))
    err = scene.world.error_bound + 5e-4
    open_w = np.minimum(widths + 0.02, 0.08)
    exact = np.array([_fcl_hits(p, w, meshes, 0.0) for p, w in zip(poses, open_w)])
    assert 0.2 < exact.mean() < 0.9  # both outcomes are well represented
    assert (hit == exact).mean() > 0.95
    for k in np.nonzero(hit != exact)[0]:  # disagreements only within the stated tolerances
        if hit[k]:
            assert _fcl_hits(poses[k], open_w[k], meshes, tol + err), k
        else:
            assert not _fcl_hits(poses[k], open_w[k], meshes, -err), k


# ------------------------------------------------------------------------ coverage and curve
def _at(points) -> np.ndarray:
    return np.stack([_placed(*p) for p in points])


def test_coverage_radius_is_2cm_on_the_gripper_base():
    gt = _at([[0, 0, 0], [1, 0, 0]])
    pred = _at([[0.019, 0, 0], [0, 0.021, 0], [1, 0, 0.0211]])
    pred[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # rotations play no part
    cover = coverage(pred, np.array([0.3, 0.9, 0.5]), gt)
    np.testing.assert_array_equal(cover, [0.3, -np.inf])
    assert coverage(pred[:0], np.zeros(0), gt).tolist() == [-np.inf, -np.inf]
    assert len(coverage(pred, np.ones(3), gt[:0])) == 0
    with pytest.raises(ValueError, match="scores"):
        coverage(pred, np.ones(2), gt)


def test_curve_worked_out_by_hand():
    """4 predictions, scores 0.9, 0.8, 0.8, 0.3, success T F T F; 4 GT grasps covered by the
    predictions scoring 0.9, 0.8 and 0.3, the fourth by none.

    thresholds 0.9 / 0.8 / 0.3 keep 1 / 3 / 4: success 1, 2/3, 1/2; coverage 1/4, 2/4, 3/4.
    """
    pred = _at([[0, 0, 0], [1, 0, 0], [5, 0, 0], [2, 0, 0]])
    scores = np.array([0.9, 0.8, 0.8, 0.3])
    success = np.array([True, False, True, False])
    gt = _at([[0.01, 0, 0], [1, 0.015, 0], [2, 0, -0.01], [3, 0, 0]])
    cover = coverage(pred, scores, gt)
    np.testing.assert_array_equal(cover, [0.9, 0.8, 0.3, -np.inf])
    curve = success_coverage_curve(scores, success, cover)
    np.testing.assert_allclose(curve.thresholds, [0.9, 0.8, 0.3])
    np.testing.assert_array_equal(curve.n_kept, [1, 3, 4])
    np.testing.assert_allclose(curve.success, [1, 2 / 3, 1 / 2])
    np.testing.assert_allclose(curve.coverage, [0.25, 0.5, 0.75])
    at = success_at_coverage(curve, (0.1, 0.2, 0.3, 0.4, 0.5, 0.8))
    expected = [1.0, 1.0, 1 - 0.2 / 3, 1 - 0.6 / 3, 2 / 3]
    np.testing.assert_allclose([at[k] for k in (0.1, 0.2, 0.3, 0.4, 0.5)], expected)
    assert math.isnan(at[0.8])  # never reached
    area = 0.25 * 1 + 0.25 * (1 + 2 / 3) / 2 + 0.25 * (2 / 3 + 1 / 2) / 2
    assert curve_area(curve) == pytest.approx(area)
    result = evaluate_pooled(scores, success, cover)
    assert result.max_coverage == 0.75 and result.mean_success == pytest.approx(area / 0.75)


def test_empty_curves_give_nan():
    curve = success_coverage_curve(np.zeros(0), np.zeros(0, bool), np.full(3, -np.inf))
    assert len(curve) == 0 and math.isnan(curve_area(curve))
    assert all(math.isnan(v) for v in success_at_coverage(curve).values())
    no_gt = success_coverage_curve(np.ones(2), np.ones(2, bool), np.zeros(0))
    assert math.isnan(no_gt.max_coverage) and math.isnan(curve_area(no_gt))


def _frame(instances, table=None) -> NocsFrame:
    extra = {} if table is None else {"table_plane": np.asarray(table)}
    return NocsFrame(np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1), np.float32),
                     np.full((1, 1), 255, np.uint8), None, np.eye(3), instances,
                     extra=extra)  # fmt: skip


def _instance(inst: int, category: str, x: float = 0.0) -> NocsInstance:
    return NocsInstance(inst, get_category(category).nocs_id, category, None, np.eye(3),
                        np.array([x, 0.0, H / 2]), 1.0)  # fmt: skip


class _GT:
    def __init__(self, poses, inst_ids):
        self.poses, self.inst_ids = poses, np.asarray(inst_ids)


def test_pooling_over_frames_and_categories(scene, sphere_scene):
    good, narrow, beside = lateral(2 * R), lateral(0.03), lateral(0.04, x=0.15)
    frame_a = _frame([_instance(1, "can")])
    pred_a = GraspSet(np.concatenate([good, narrow, beside]), np.array([2 * R, 0.03, 0.04]),
                      np.array([0.9, 0.5, 0.2]))  # fmt: skip
    gt_a = _GT(np.concatenate([good, lateral(2 * R, z=0.1)]), [1, 1])
    frame_b = _frame([_instance(1, "bottle")])
    pred_b = GraspSet(grasp_pose(np.array([-R, 0, 0.2]), ALONG_Y, ALONG_X, 2 * R)[None],
                      np.array([2 * R]), np.array([0.7]))  # fmt: skip
    gt_b = _GT(pred_b.poses.copy(), [1])
    metric = GraspSuccessCoverage()
    check_a = metric.update(frame_a, scene, pred_a, gt_a)
    check_b = metric.update(frame_b, sphere_scene, pred_b, gt_b)
    np.testing.assert_array_equal(check_a.success, [True, False, False])
    assert check_b.success.all()
    result = metric.compute()
    # pooled: success 1 (0.9), 2/2 (0.7), 2/3 (0.5), 2/4 (0.2); coverage 1/3, 2/3, 2/3, 2/3
    np.testing.assert_allclose(result.curve.success, [1, 1, 2 / 3, 1 / 2])
    np.testing.assert_allclose(result.curve.coverage, [1 / 3, 2 / 3, 2 / 3, 2 / 3])
    assert result.n_frames == 2 and result.n_predictions == 4 and result.n_ground_truth == 3
    assert set(result.per_category) == {"bottle", "can"}
    can = result.per_category["can"]
    np.testing.assert_allclose(can.curve.success, [1, 1 / 2, 1 / 3])
    np.testing.assert_allclose(can.curve.coverage, [1 / 2, 1 / 2, 1 / 2])
    assert result.per_category["bottle"].success_at[0.5] == 1.0
    metrics = result.metrics("test")
    assert metrics["test/success_at_30"] == pytest.approx(1.0)
    assert "test/can/auc" in metrics
    # a frame without predictions still counts its GT grasps (uncovered)
    empty = GraspSet(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0))
    assert len(metric.update(frame_a, scene, empty, gt_a)) == 0
    assert metric.compute().n_ground_truth == 5 and metric.compute().max_coverage == 2 / 5
    metric.reset()
    assert metric.compute().n_predictions == 0


# ------------------------------------------------------------------------ frames and tables
def test_table_plane_fitted_to_background_depth():
    """A tilted table seen by a pinhole camera, plus an object's pixels that must be ignored."""
    h, w, f = 120, 160, 140.0
    K = np.array([[f, 0, 79.5], [0, f, 59.5], [0, 0, 1.0]])
    tilt = math.radians(50)
    n = np.array([0.0, -math.sin(tilt), -math.cos(tilt)])  # camera looks down onto the table
    d = -0.6
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([(u - K[0, 2]) / f, (v - K[1, 2]) / f, np.ones_like(u, float)], axis=-1)
    depth = (d / (rays @ n)).astype(np.float32)
    depth[depth < 0] = 0
    mask = np.full((h, w), 255, np.uint8)
    mask[40:70, 60:100] = 1
    depth[40:70, 60:100] *= 0.8  # the object, in front of the table
    R = np.stack([np.cross(n, [1.0, 0, 0]), n, [1.0, 0, 0]], axis=1)  # canonical y = table up
    R[:, 0] = np.cross(R[:, 1], R[:, 2])
    inst = NocsInstance(1, 4, "can", None, R, n * (d + 0.05) + [0, 0.0, 0.0], 0.1)
    frame = NocsFrame(np.zeros((h, w, 3), np.uint8), depth, mask, None, K, [inst])
    plane = fit_table_plane(frame)
    assert plane is not None
    assert np.degrees(np.arccos(np.clip(plane[:3] @ n, -1, 1))) < 0.5
    assert plane[3] == pytest.approx(d, abs=2e-3)
    scene = SceneGeometry.from_frame(frame, lambda i: trimesh.creation.box((0.5, 0.5, 0.5)))
    np.testing.assert_allclose(scene.table, plane)  # "auto" without a plane in the frame: fit
    frame.extra["table_plane"] = np.array([0, 0, 1.0, -2.0])
    assert SceneGeometry.from_frame(frame, lambda i: None, table="frame").table[3] == -2.0
    assert SceneGeometry.from_frame(frame, lambda i: None, table="none").table is None
    frame.depth[:] = 0  # nothing to fit
    assert fit_table_plane(frame) is None
    with pytest.raises(ValueError, match="no table plane"):
        SceneGeometry.from_frame(frame, lambda i: None, table="fit")


def test_open_meshes_are_repaired_or_replaced_by_their_hull():
    box = trimesh.creation.box((1.0, 0.5, 0.5))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)  # one face missing
    cache = ObjectGeometryCache(resolution=16)
    grid, approximate = cache.grid("open", open_box)
    assert not approximate and grid([[0.0, 0.0, 0.0]])[0] < 0  # hole filled: a solid again
    shells = trimesh.util.concatenate([open_box, open_box.copy().apply_translation([3, 0, 0])])
    shells.faces = shells.faces[: len(shells.faces) - 4]  # holes too big to fill
    _, approximate = cache.grid("broken", shells)
    assert approximate
    assert cache.grid("open", box)[0] is grid  # cached by key


@pytest.fixture(scope="module")
def generated_frame(tiny_object_set):
    """A frame of our scene machinery (layout, camera, scene grasps), without rendering."""
    from scenegrasp.geometry.camera import Intrinsics
    from scenegrasp.objects.object_set import ObjectSet
    from scenegrasp.scenes.grasps import SceneGraspLabeller
    from scenegrasp.scenes.layout import (
        CameraSamplingConfig,
        LayoutConfig,
        ObjectPool,
        sample_camera,
        sample_layout,
    )
    from scenegrasp.scenes.synthesize import table_plane

    pool = ObjectPool(ObjectSet(tiny_object_set), "train")
    rng = np.random.default_rng(3)
    layout = sample_layout(pool, LayoutConfig(n_objects=(4, 5), n_distractors=(0, 0)), rng)
    camera = sample_camera(layout, Intrinsics(144.4, 144.4, 79.5, 59.5, 160, 120),
                           CameraSamplingConfig(), rng)  # fmt: skip
    w2c = camera.world_to_cam
    grasps = SceneGraspLabeller(pool)(layout, w2c)
    entries, instances = {}, []
    for o in layout.objects:
        entries[o.model_id] = o.entry
        instances.append(NocsInstance(o.inst_id, o.entry.class_id, o.model_id,
                                      o.entry.item.record.synset, w2c[:3, :3] @ o.rotation,
                                      w2c[:3, :3] @ o.translation + w2c[:3, 3], o.scale))  # fmt: skip
    frame = _frame(instances, table_plane(w2c))
    return frame, grasps, lambda inst: pool.mesh(entries[inst.model_id])


def test_ground_truth_scene_grasps_as_predictions(generated_frame):
    """GT grasps scored as predictions: full coverage; they pass the analytic check (all of them
    here: the scene labeller kept them with 2 mm clearance and a 5 cm approach path)."""
    frame, gt, mesh_for = generated_frame
    assert len(gt.poses) > 100
    metric = GraspSuccessCoverage(mesh_for)
    pred = GraspSet(gt.poses, gt.widths, np.ones(len(gt.poses)))
    check = metric.update(frame, None, pred, gt)
    result = metric.compute()
    assert result.max_coverage == 1.0 and result.success_at[0.5] == check.success.mean()
    assert check.success.mean() >= 0.98, (check.collision_free.mean(), check.contact.mean())
    np.testing.assert_array_equal(check.inst_id[check.success], gt.inst_ids[check.success])
    # posed meshes lie where the instances say
    geometry = SceneGeometry.from_frame(frame, mesh_for)
    for obj, inst in zip(geometry.objects, frame.instances):
        np.testing.assert_allclose(obj.mesh.vertices[:5],
                                   inst.to_camera(mesh_for(inst).vertices[:5]), atol=1e-9)  # fmt: skip
    # a 2 cm shift along the closing direction makes them fail
    moved = gt.poses.copy()
    moved[:, :3, 3] += 0.02 * moved[:, :3, 0]
    assert check_grasps(geometry, moved, gt.widths).success.mean() < 0.5


def test_bench_reports_speed():
    out = bench_grasp_check(n_grasps=400, repeats=1)
    assert out["n_objects"] == 5 and out["n_faces"] > 15000
    assert out["random_grasps_per_s"] > 0 and out["free_collision_free_fraction"] == 1.0
