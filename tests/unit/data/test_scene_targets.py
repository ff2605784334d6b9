"""Stage-2 scene targets: heatmap moments, field ownership, symmetry, embeddings, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scenegrasp.data.scene_targets import (
    POSE_DIM,
    SceneTargetConfig,
    canonical_symmetric_rotation,
    cell_centres,
    make_scene_targets,
    render_gaussian,
)
from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance

BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG = 1, 2, 3, 4, 5, 6
E = 4


def _rect(shape, v0, v1, u0, u1):
    m = np.zeros(shape, dtype=bool)
    m[v0:v1, u0:u1] = True
    return m


def _ellipse(shape, cu, cv, a, b, angle):
    v, u = np.mgrid[: shape[0], : shape[1]]
    c, s = np.cos(angle), np.sin(angle)
    x, y = (u - cu) * c + (v - cv) * s, -(u - cu) * s + (v - cv) * c
    return (x / a) ** 2 + (y / b) ** 2 <= 1.0


def _ry(angle):
    return Rotation.from_rotvec([0.0, angle, 0.0]).as_matrix()


def _inst(inst_id, class_id, *, rotation=None, t=(0.1, -0.05, 0.8), scale=0.2, posed=True, **kw):
    if not posed:
        return NocsInstance(inst_id, class_id, f"model_{inst_id}", **kw)
    rotation = np.eye(3) if rotation is None else rotation
    return NocsInstance(
        inst_id,
        class_id,
        f"model_{inst_id}",
        rotation=rotation,
        translation=np.asarray(t, dtype=float),
        scale=scale,
        size=np.array([0.5, 0.6, 0.62]),
        **kw,
    )


def _frame(shape, pairs, *, depth_clean=None, frame_id="test/0000/0000"):
    mask = np.full(shape, BACKGROUND_ID, dtype=np.uint8)
    for inst, m in pairs:
        mask[m] = inst.inst_id
    rng = np.random.default_rng(0)
    return NocsFrame(
        color=rng.integers(0, 256, (*shape, 3), dtype=np.uint8),
        depth=np.full(shape, 0.75, dtype=np.float32),
        mask=mask,
        coord=None,
        intrinsics=np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]]),
        instances=[inst for inst, _ in pairs],
        depth_clean=depth_clean,
        frame_id=frame_id,
    )


def _embeddings(*inst_ids):
    return {f"model_{i}": np.arange(E, dtype=np.float32) + 10 * i for i in inst_ids}


def _config(**kw):
    return SceneTargetConfig(embedding_dim=E, **kw)


def _pose_values(inst, rotation=None):
    R = inst.rotation if rotation is None else rotation
    return np.concatenate([R.reshape(-1), inst.translation, [inst.scale]])


# --------------------------------------------------------------------------------------------
# Heatmap
# --------------------------------------------------------------------------------------------


def test_heatmap_centre_and_covariance_match_the_mask_moments():
    shape = (200, 240)
    m = _ellipse(shape, 117.3, 92.6, 40, 14, np.deg2rad(30))
    frame = _frame(shape, [(_inst(1, CAMERA), m)])
    targets = make_scene_targets(frame, None, _config())
    vs, us = np.nonzero(m)
    mean = np.array([us.mean(), vs.mean()])
    cov = np.cov(np.stack([us, vs]).astype(float))

    heat = targets.heatmap.astype(np.float64)
    v, u = np.mgrid[: shape[0], : shape[1]]
    weight = heat / heat.sum()
    fit_mean = np.array([(weight * u).sum(), (weight * v).sum()])
    du, dv = u - fit_mean[0], v - fit_mean[1]
    fit_cov = np.array(
        [
            [(weight * du * du).sum(), (weight * du * dv).sum()],
            [(weight * du * dv).sum(), (weight * dv * dv).sum()],
        ]
    )
    np.testing.assert_allclose(fit_mean, mean, atol=1e-3)
    np.testing.assert_allclose(fit_cov, 0.8 * cov, rtol=2e-3, atol=1e-2)
    assert heat.max() == 1.0
    pv, pu = np.unravel_index(np.argmax(heat), shape)
    assert abs(pu - mean[0]) <= 1 and abs(pv - mean[1]) <= 1
    np.testing.assert_allclose(targets.instances.centre_px[0], mean, atol=1e-4)


def test_heatmap_covariance_factor_is_used():
    shape = (160, 160)
    m = _ellipse(shape, 80, 80, 30, 12, 0.0)
    heats = [
        make_scene_targets(_frame(shape, [(_inst(1, CAMERA), m)]), None, _config(**kw)).heatmap
        for kw in ({}, {"heatmap_cov_factor": 0.4})
    ]
    u = np.arange(160) - 80.0
    var = [(h[80] * u**2).sum() / h[80].sum() for h in heats]  # the row through the centre
    assert var[1] / var[0] == pytest.approx(0.5, rel=1e-3)


def test_heatmap_is_the_max_over_instances():
    shape = (48, 64)
    a = _ellipse(shape, 22, 24, 14, 10, 0.3)
    b = _ellipse(shape, 42, 22, 14, 10, -0.2) & ~a
    both = make_scene_targets(
        _frame(shape, [(_inst(1, CAMERA), a), (_inst(2, LAPTOP), b)]), None, _config()
    )
    alone = [
        make_scene_targets(_frame(shape, [(_inst(k + 1, CAMERA), m)]), None, _config()).heatmap
        for k, m in enumerate((a, b))
    ]
    assert (np.minimum(*alone) > 0.1).any()  # the Gaussians overlap
    np.testing.assert_array_equal(both.heatmap, np.maximum(*alone))


def test_render_gaussian_floors_thin_masks():
    heat, peak = render_gaussian(np.array([10.0, 5.0]), np.zeros((2, 2)), (12, 20))
    assert peak == (10, 5) and heat[5, 10] == 1.0
    assert heat[5, 11] == pytest.approx(np.exp(-0.5), rel=1e-6)  # unit variance


# --------------------------------------------------------------------------------------------
# Fields and ownership
# --------------------------------------------------------------------------------------------


def _two_rects(shape=(48, 64)):
    a = _rect(shape, 0, 24, 0, 32)
    b = _rect(shape, 24, 48, 32, 64)
    ia = _inst(1, CAMERA, rotation=Rotation.from_rotvec([0.2, 0.4, -0.1]).as_matrix())
    ib = _inst(2, LAPTOP, rotation=Rotation.from_rotvec([-0.5, 0.1, 0.3]).as_matrix(), t=(0, 0, 1))
    return _frame(shape, [(ia, a), (ib, b)]), (ia, ib), (a, b)


def _check_fields(targets, owners, instances, embeddings):
    """Owned cells carry their owner's pose and embedding, the rest zeros."""
    assert (targets.field_mask == (owners >= 0)).all()
    np.testing.assert_array_equal(targets.instance_map, owners)
    for k, inst in enumerate(instances):
        cells = owners == k
        assert cells.any()
        want_pose = np.repeat(_pose_values(inst)[:, None], cells.sum(), 1)
        np.testing.assert_allclose(targets.pose[:, cells], want_pose, rtol=1e-6)
        want = embeddings[inst.model_id][:, None]
        np.testing.assert_array_equal(
            targets.embedding[:, cells], np.broadcast_to(want, (E, cells.sum()))
        )
    assert not targets.pose[:, owners < 0].any() and not targets.embedding[:, owners < 0].any()


def test_mask_ownership_reads_the_cell_centre_pixel():
    frame, instances, masks = _two_rects()
    emb = _embeddings(1, 2)
    targets = make_scene_targets(frame, emb, _config(ownership="mask"))
    rows, cols = cell_centres(frame.shape, 8)
    np.testing.assert_array_equal(rows, [4, 12, 20, 28, 36, 44])
    owners = np.full((6, 8), -1)
    for k, m in enumerate(masks):
        owners[m[np.ix_(rows, cols)]] = k
    assert targets.pose.shape == (POSE_DIM, 6, 8) and targets.embedding.shape == (E, 6, 8)
    _check_fields(targets, owners, instances, emb)
    assert (targets.embedding_mask == targets.field_mask).all()
    np.testing.assert_array_equal(targets.field_heatmap, targets.heatmap[np.ix_(rows, cols)])


def test_heatmap_ownership_is_the_argmax_above_the_threshold():
    frame, instances, masks = _two_rects()
    emb = _embeddings(1, 2)
    targets = make_scene_targets(frame, emb, _config())
    rows, cols = cell_centres(frame.shape, 8)
    heats = np.stack(
        [
            make_scene_targets(_frame(frame.shape, [(i, m)]), None, _config()).heatmap
            for i, m in zip(instances, masks)
        ]
    )[:, rows][:, :, cols]
    owners = np.where(heats.max(0) >= 0.3, heats.argmax(0), -1)
    assert (owners == -1).any() and (owners >= 0).sum() > 2
    _check_fields(targets, owners, instances, emb)


def test_background_cells_inside_the_gaussian_are_owned_with_heatmap_ownership():
    shape = (48, 64)
    ring = _ellipse(shape, 32, 24, 20, 16, 0.0) & ~_ellipse(shape, 32, 24, 12, 9, 0.0)
    frame = _frame(shape, [(_inst(1, CAMERA), ring)])
    by_heat = make_scene_targets(frame, None, _config())
    by_mask = make_scene_targets(frame, None, _config(ownership="mask"))
    centre = (24 // 8, 32 // 8)
    rows, cols = cell_centres(shape, 8)
    assert not ring[rows[centre[0]], cols[centre[1]]]  # the ring's mean is off its mask
    assert by_heat.field_mask[centre] and by_mask.field_mask[centre]  # the peak cell rule
    hole_cells = ~ring[np.ix_(rows, cols)] & (by_heat.field_heatmap >= 0.3)
    assert hole_cells.sum() > 1 and by_heat.field_mask[hole_cells].all()
    assert by_mask.field_mask[hole_cells].sum() == 1  # only the peak cell


def test_a_small_instance_owns_its_peak_cell():
    shape = (48, 64)
    tiny = _rect(shape, 0, 4, 0, 5)  # 20 pixels, far from the cell's sample pixel (4, 4)
    targets = make_scene_targets(_frame(shape, [(_inst(1, CAMERA), tiny)]), None, _config())
    assert targets.field_heatmap[0, 0] < 0.3
    assert targets.field_mask[0, 0] and targets.field_mask.sum() == 1
    assert targets.instance_map[0, 0] == 0


def test_field_mask_is_owned_cells_and_instance_map_points_into_the_table():
    frame, _, _ = _two_rects()
    targets = make_scene_targets(frame, None, _config())
    table = targets.instances
    assert table.count == 2 and table.valid[:2].all() and not table.valid[2:].any()
    owned = targets.instance_map[targets.field_mask]
    assert set(owned.tolist()) == {0, 1} and (targets.instance_map[~targets.field_mask] == -1).all()
    np.testing.assert_array_equal(table.inst_id[:2], [1, 2])
    np.testing.assert_array_equal(table.class_id[:2], [CAMERA, LAPTOP])
    np.testing.assert_array_equal(table.inst_id[2:], -1)
    np.testing.assert_array_equal(table.class_id[2:], -1)
    assert targets.instance_map.dtype == np.int16 and table.handle_visible.dtype == np.int8


# --------------------------------------------------------------------------------------------
# Which instances get targets
# --------------------------------------------------------------------------------------------


def test_distractors_are_background_unless_included():
    shape = (48, 64)
    d, m = _rect(shape, 8, 40, 0, 20), _rect(shape, 8, 40, 40, 64)
    frame = _frame(shape, [(_inst(1, 0), d), (_inst(2, MUG), m)])
    default = make_scene_targets(frame, None, _config())
    assert (default.segmentation[d] == 0).all() and (default.segmentation[m] == MUG).all()
    assert default.heatmap[24, 10] < 1e-3 and default.instances.count == 1
    assert default.instances.class_id[0] == MUG
    assert (default.instance_map[:, :2] == -1).all()

    included = make_scene_targets(frame, None, _config(include_distractors=True))
    assert (included.segmentation[d] == 0).all()
    assert included.instances.count == 2 and included.instances.class_id[0] == 0
    assert included.heatmap[d].max() == 1.0 and (included.instance_map[:, :2] == 0).any()


def test_instances_below_min_pixels_get_no_targets_but_keep_their_segmentation():
    shape = (48, 64)
    small = _rect(shape, 10, 29, 10, 11)  # 19 pixels
    big = _rect(shape, 16, 48, 32, 64)
    pairs = [(_inst(1, BOWL, posed=False), small), (_inst(2, CAN), big)]
    targets = make_scene_targets(_frame(shape, pairs), None, _config())  # no pose needed
    assert targets.instances.count == 1 and targets.instances.inst_id[0] == 2
    assert targets.heatmap[small].max() < 1e-3
    assert (targets.segmentation[small] == BOWL).all()
    with pytest.raises(ValueError, match=r"instance 1 \(bowl.*has no pose"):
        make_scene_targets(_frame(shape, pairs), None, _config(min_pixels=19))


def test_missing_pose_is_an_error_naming_frame_and_instance():
    shape = (48, 64)
    frame = _frame(shape, [(_inst(7, MUG, posed=False), _rect(shape, 0, 20, 0, 20))])
    with pytest.raises(ValueError, match=r"frame 'test/0000/0000'.*instance 7 .*no pose"):
        make_scene_targets(frame, None, _config())


def test_unposed_instances_can_be_ignored():
    shape = (48, 64)
    lost = _inst(7, MUG, posed=False, extra={"pose_error": "too few valid depth pixels"})
    pairs = [(lost, _rect(shape, 0, 20, 0, 20)), (_inst(8, CAN), _rect(shape, 24, 48, 32, 64))]
    with pytest.raises(ValueError, match=r"instance 7 .*no pose \(too few valid depth pixels\)"):
        make_scene_targets(_frame(shape, pairs), None, _config())
    targets = make_scene_targets(_frame(shape, pairs), None, _config(unposed="ignore"))
    assert targets.instances.count == 1 and targets.instances.inst_id[0] == 8
    assert targets.heatmap[:20, :20].max() < 1e-3 and (targets.segmentation[:20, :20] == MUG).all()


def test_instances_marked_ignored_are_background():
    shape = (48, 64)
    ignored = _inst(2, LAPTOP, posed=False, extra={"ignored": True})
    pairs = [(ignored, _rect(shape, 0, 48, 0, 32)), (_inst(3, MUG), _rect(shape, 0, 48, 32, 64))]
    targets = make_scene_targets(_frame(shape, pairs), None, _config(include_distractors=True))
    assert targets.instances.count == 1 and (targets.segmentation[:, :32] == 0).all()
    only_mug = make_scene_targets(_frame(shape, pairs[1:]), None, _config())
    np.testing.assert_array_equal(targets.heatmap, only_mug.heatmap)


def test_nan_in_a_used_pose_is_an_error():
    shape = (48, 64)
    inst = _inst(3, CAMERA)
    frame = _frame(shape, [(inst, _rect(shape, 0, 20, 0, 20))])
    inst.translation[1] = np.nan  # slipped past construction
    with pytest.raises(ValueError, match=r"instance 3 .*non-finite pose"):
        make_scene_targets(frame, None, _config())


def test_too_many_instances_is_an_error():
    shape = (48, 64)
    pairs = [(_inst(k + 1, CAMERA), _rect(shape, 0, 48, 16 * k, 16 * k + 16)) for k in range(4)]
    table = make_scene_targets(_frame(shape, pairs), None, _config(max_instances=4)).instances
    assert table.count == 4 and table.valid.all()
    with pytest.raises(ValueError, match=r"4 instances with targets.*max_instances=3"):
        make_scene_targets(_frame(shape, pairs), None, _config(max_instances=3))


def test_empty_frame_has_zero_targets():
    targets = make_scene_targets(_frame((48, 64), []), None, _config())
    assert not targets.heatmap.any() and not targets.segmentation.any()
    assert not targets.field_mask.any() and (targets.instance_map == -1).all()
    assert targets.instances.count == 0 and targets.instances.valid.shape == (16,)


# --------------------------------------------------------------------------------------------
# Rotations
# --------------------------------------------------------------------------------------------


def _targets_for(class_id, rotation, t=(0.1, -0.05, 0.8), handle_visible=None, **config):
    shape = (48, 64)
    inst = _inst(1, class_id, rotation=rotation, t=t, handle_visible=handle_visible)
    frame = _frame(shape, [(inst, _rect(shape, 8, 40, 16, 48))])
    return make_scene_targets(frame, None, _config(**config))


def _field_rotation(targets):
    i, j = np.argwhere(targets.field_mask)[0]
    return targets.pose[:9, i, j].reshape(3, 3)


@pytest.mark.parametrize("class_id", [BOTTLE, BOWL, CAN])
def test_symmetric_rotations_about_y_give_one_target(class_id):
    R1 = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix()
    R2 = R1 @ _ry(1.3)
    a, b = _targets_for(class_id, R1), _targets_for(class_id, R2)
    np.testing.assert_allclose(_field_rotation(a), _field_rotation(b), atol=1e-6)
    np.testing.assert_allclose(a.instances.rotation[0], b.instances.rotation[0], atol=1e-6)
    np.testing.assert_allclose(a.instances.rotation_raw[0], R1, atol=1e-7)
    np.testing.assert_allclose(b.instances.rotation_raw[0], R2, atol=1e-7)
    rel = R1.T @ _field_rotation(a)  # target = R1 @ Ry(phi)
    np.testing.assert_allclose(rel[1], [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(rel[:, 1], [0, 1, 0], atol=1e-6)
    # the rule: z points to the camera, x is normal to the viewing ray
    target = a.instances.rotation[0].astype(float)
    t = a.instances.translation[0].astype(float)
    assert target[:, 2] @ -t > 0 and abs(target[:, 0] @ t) < 1e-6


def test_non_symmetric_and_unknown_handle_rotations_are_untouched():
    R = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix()
    for class_id in (CAMERA, LAPTOP):
        np.testing.assert_allclose(_field_rotation(_targets_for(class_id, R)), R, atol=1e-7)
    for visible in (True, None):
        np.testing.assert_allclose(
            _field_rotation(_targets_for(MUG, R, handle_visible=visible)), R, atol=1e-7
        )
    hidden = [_targets_for(MUG, R @ _ry(a), handle_visible=False) for a in (0.0, 2.0)]
    assert not np.allclose(_field_rotation(hidden[0]), R, atol=1e-3)
    np.testing.assert_allclose(_field_rotation(hidden[0]), _field_rotation(hidden[1]), atol=1e-6)
    assert hidden[0].instances.handle_visible[0] == 0
    off = _targets_for(BOTTLE, R, canonicalize_symmetric=False)
    np.testing.assert_allclose(_field_rotation(off), R, atol=1e-7)


def test_canonical_rotation_properties_over_random_poses():
    rng = np.random.default_rng(3)
    for R in Rotation.random(50, random_state=4).as_matrix():
        t = rng.normal(size=3) + np.array([0, 0, 2.0])
        C = canonical_symmetric_rotation(R, t)
        np.testing.assert_allclose(C.T @ C, np.eye(3), atol=1e-12)
        assert np.linalg.det(C) == pytest.approx(1.0)
        np.testing.assert_allclose(C[:, 1], R[:, 1], atol=1e-12)
        np.testing.assert_allclose(
            canonical_symmetric_rotation(R @ _ry(rng.uniform(-3, 3)), t), C, atol=1e-9
        )
    # degenerate: t along the symmetry axis, or t = 0, falls back to camera -z, then x
    for t in ([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]):
        C = canonical_symmetric_rotation(np.eye(3), np.array(t))
        np.testing.assert_allclose(C, np.eye(3) @ _ry(np.pi), atol=1e-12)
    C = canonical_symmetric_rotation(
        Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix(), np.zeros(3)
    )
    np.testing.assert_allclose(C.T @ C, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("class_id", [BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG])
def test_rotation_targets_are_orthonormal(class_id):
    for R in Rotation.random(5, random_state=class_id).as_matrix():
        targets = _targets_for(class_id, R)
        for i, j in np.argwhere(targets.field_mask):
            Rt = targets.pose[:9, i, j].reshape(3, 3).astype(np.float64)
            np.testing.assert_allclose(Rt.T @ Rt, np.eye(3), atol=1e-6)
            assert np.linalg.det(Rt) == pytest.approx(1.0, abs=1e-6)


# --------------------------------------------------------------------------------------------
# Embeddings, stride, depth, config
# --------------------------------------------------------------------------------------------


def test_no_embeddings_give_zero_embedding_targets():
    frame, _, _ = _two_rects()
    targets = make_scene_targets(frame, None, _config())
    assert not targets.embedding.any() and not targets.embedding_mask.any()
    assert not targets.instances.embedding_valid.any() and targets.field_mask.any()


def test_missing_embedding_modes():
    frame, _, _ = _two_rects()
    emb = _embeddings(1)
    with pytest.raises(ValueError, match=r"no embedding for instance 2 .*'model_2'"):
        make_scene_targets(frame, emb, _config())
    targets = make_scene_targets(frame, emb, _config(missing_embedding="zero"))
    np.testing.assert_array_equal(targets.instances.embedding_valid[:3], [True, False, False])
    of_b = targets.instance_map == 1
    assert targets.field_mask[of_b].all() and not targets.embedding_mask[of_b].any()
    assert not targets.embedding[:, of_b].any()
    assert targets.embedding_mask[targets.instance_map == 0].all()


@pytest.mark.parametrize(
    ("vector", "message"),
    [(np.zeros(E + 1), r"shape \(5,\), expected \(4,\)"), (np.full(E, np.nan), "not finite")],
)
def test_bad_embedding_vectors_are_errors(vector, message):
    frame, _, _ = _two_rects()
    emb = {**_embeddings(1, 2), "model_2": vector}
    with pytest.raises(ValueError, match=message):
        make_scene_targets(frame, emb, _config())


def test_image_size_must_be_a_multiple_of_the_stride():
    shape = (50, 64)
    frame = _frame(shape, [(_inst(1, CAMERA), _rect(shape, 0, 20, 0, 20))])
    with pytest.raises(ValueError, match=r"64 x 50 is not a multiple of the stride 8"):
        make_scene_targets(frame, None, _config())
    frame = _frame((48, 64), [(_inst(1, CAMERA), _rect((48, 64), 0, 20, 0, 20))])
    targets = make_scene_targets(frame, None, _config(stride=4))
    assert targets.pose.shape == (POSE_DIM, 12, 16) and targets.field_mask.shape == (12, 16)


def test_depth_target_prefers_the_clean_depth():
    frame, _, _ = _two_rects()
    np.testing.assert_array_equal(make_scene_targets(frame, None, _config()).depth, frame.depth)
    clean = np.full(frame.shape, 0.5, dtype=np.float32)
    with_clean = _frame(
        frame.shape, [(i, frame.mask == i.inst_id) for i in frame.instances], depth_clean=clean
    )
    targets = make_scene_targets(with_clean, None, _config())
    np.testing.assert_array_equal(targets.depth, clean)
    assert targets.depth.dtype == np.float32 and targets.segmentation.dtype == np.int64


@pytest.mark.parametrize(
    "bad",
    [
        {"stride": 0},
        {"min_pixels": 1.5},
        {"heatmap_cov_factor": 0.0},
        {"missing_embedding": "skip"},
        {"ownership": "box"},
        {"field_threshold": 1.5},
        {"unposed": "drop"},
    ],
)
def test_bad_config_values_are_rejected(bad):
    with pytest.raises(ValueError, match=f"target.{next(iter(bad))}"):
        SceneTargetConfig(**bad)


# --------------------------------------------------------------------------------------------
# NOCS-map targets
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("class_id", "spin"), [(CAMERA, 0.0), (BOTTLE, 1.3)])
def test_nocs_targets_describe_the_same_points_as_the_pose_target(class_id, spin):
    """t + R_target s p' is the camera point t + R_raw s p, for every pixel: the map is rotated
    exactly like a symmetric object's pose target (and left alone for the others)."""
    shape = (48, 64)
    R = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix() @ _ry(spin)
    inst = _inst(1, class_id, rotation=R)
    frame = _frame(shape, [(inst, _rect(shape, 8, 40, 16, 48))])
    rng = np.random.default_rng(1)
    frame.coord = np.full((*shape, 3), np.nan, dtype=np.float32)
    frame.coord[8:40, 16:48] = rng.uniform(-0.4, 0.4, (32, 32, 3))
    frame.coord[10, 20] = np.nan  # a pixel without a coordinate is left out
    targets = make_scene_targets(frame, None, _config())
    assert targets.nocs is not None and targets.nocs_mask is not None
    assert targets.nocs_mask.sum() == 32 * 32 - 1 and not targets.nocs_mask[10, 20]
    rows, cols = np.nonzero(targets.nocs_mask)
    raw = frame.coord[rows, cols].astype(np.float64) @ R.T
    fitted = targets.nocs[:, rows, cols].T.astype(np.float64) @ targets.instances.rotation[0].T
    np.testing.assert_allclose(fitted, raw, atol=1e-5)
    if spin == 0.0:
        np.testing.assert_allclose(
            targets.nocs[:, rows, cols].T, frame.coord[rows, cols], atol=1e-6
        )


def test_a_frame_without_a_nocs_map_has_an_empty_nocs_mask():
    shape = (48, 64)
    frame = _frame(shape, [(_inst(1, CAMERA), _rect(shape, 8, 40, 16, 48))])
    targets = make_scene_targets(frame, None, _config())
    assert targets.nocs_mask is not None and not targets.nocs_mask.any()
