"""Depth refinement: back-projection against a loop, known motions recovered from the visible
side of a mesh, the limits that leave an object alone, and the predictor's option."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.config import ConfigError, compose_config, dataclass_from_config
from scenegrasp.inference.depth_refine import (
    DepthRefineConfig,
    observed_points,
    refine_motion,
    refine_objects,
)
from scenegrasp.inference.predictor import InferenceObject, Predictor
from scenegrasp.predictions import Grasps

K = np.array([[300.0, 0.0, 80.0], [0.0, 310.0, 60.0], [0.0, 0.0, 1.0]])
RIGID = DepthRefineConfig(mode="rigid", iterations=20)


def _motion(angle_deg: float, axis, shift, about=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4): a turn about the point ``about``, then a shift."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(np.radians(angle_deg) * np.asarray(axis, float)).as_matrix()
    m[:3, 3] = np.asarray(shift) + np.asarray(about) - m[:3, :3] @ np.asarray(about)
    return m


def _box_surface(motion: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points and normals on a 12 x 8 x 6 cm box 0.6 m in front of the camera, moved by
    ``motion``; turned so that three faces face the camera."""
    box = trimesh.creation.box((0.12, 0.08, 0.06))
    box.apply_transform(_motion(35.0, [1.0, 1.0, 0.3] / np.linalg.norm([1.0, 1.0, 0.3]),
                                [0.02, -0.01, 0.6]))  # fmt: skip
    box.apply_transform(motion)
    points, faces = trimesh.sample.sample_surface_even(box, count, seed=seed)
    return np.asarray(points), box.face_normals[faces]


def _visible(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    return points[(normals * -points).sum(axis=1) > 0]


def test_observed_points_match_a_pixel_loop():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 1.5, (12, 17)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = 0.0
    fast = observed_points(depth, K, stride=2)
    slow = [((u - K[0, 2]) * depth[v, u] / K[0, 0], (v - K[1, 2]) * depth[v, u] / K[1, 1],
             depth[v, u]) for v in range(0, 12, 2) for u in range(0, 17, 2) if depth[v, u] > 0]  # fmt: skip
    np.testing.assert_allclose(fast, np.array(slow), rtol=1e-6)


CENTRE = (0.02, -0.01, 0.6)


@pytest.mark.parametrize("true", [_motion(4.0, [0, 1, 0], [0.012, -0.008, 0.015], CENTRE),
                                  _motion(6.0, [1, 0, 0], [-0.01, 0.01, -0.01], CENTRE)])  # fmt: skip
def test_rigid_recovers_a_known_motion_from_the_visible_side(true):
    """The decoded surface (whole box, 2,000 points) is off by ``true`` (a turn about the box's
    centre and a shift); the camera sees only the faces of the true box turned to it (other
    samples)."""
    surface, _ = _box_surface(np.eye(4), 2000, seed=1)
    seen, normals = _box_surface(true, 4000, seed=2)
    motion = refine_motion(surface, _visible(seen, normals), RIGID)
    assert motion is not None
    centre = np.append(CENTRE, 1.0)
    assert np.linalg.norm((motion - true) @ centre) < 0.002  # the box centre, 2 mm of 1.7-2.1 cm
    turn = Rotation.from_matrix(motion[:3, :3] @ true[:3, :3].T).magnitude()
    assert np.degrees(turn) < 1.0  # of 4-6; point-to-point pairs on a 4.6 mm sample spacing


def test_translation_mode_recovers_a_shift_and_never_turns():
    true = _motion(0.0, [0, 0, 1], [0.01, 0.012, -0.008])
    surface, _ = _box_surface(np.eye(4), 2000, seed=1)
    seen, normals = _box_surface(true, 4000, seed=2)
    cfg = dataclasses.replace(RIGID, mode="translation")
    motion = refine_motion(surface, _visible(seen, normals), cfg)
    assert motion is not None and np.array_equal(motion[:3, :3], np.eye(3))
    assert np.linalg.norm(motion[:3, 3] - true[:3, 3]) < 0.002


def test_a_table_right_under_the_object_pulls_it_by_millimetres_only():
    """A table plane 1 mm under the lowest corner of the true box (camera y points down): its
    points near the box are inside the gate, the rest are not."""
    surface, _ = _box_surface(np.eye(4), 2000, seed=1)
    true = _motion(0.0, [0, 0, 1], [0.0, 0.0, 0.01])
    seen, normals = _box_surface(true, 4000, seed=2)
    xs, zs = np.meshgrid(np.linspace(-0.3, 0.3, 120), np.linspace(0.3, 0.9, 120))
    table = np.stack([xs.ravel(), np.full(xs.size, seen[:, 1].max() + 0.001), zs.ravel()], axis=1)
    scene = np.concatenate([_visible(seen, normals), table])
    centre = np.append(CENTRE, 1.0)
    for cfg in (RIGID, dataclasses.replace(RIGID, mode="translation")):
        motion = refine_motion(surface, scene, cfg)
        assert motion is not None and np.linalg.norm((motion - true) @ centre) < 0.003, cfg.mode


def test_no_motion_without_enough_points_or_over_the_limits():
    surface, _ = _box_surface(np.eye(4), 2000, seed=1)
    far = surface + np.array([0.0, 0.0, 0.5])
    assert refine_motion(surface, far, RIGID) is None  # nothing near the object
    assert refine_motion(surface, surface[:10], RIGID) is None  # under min_points
    seen, normals = _box_surface(_motion(0.0, [0, 0, 1], [0.02, 0.0, 0.0]), 4000, seed=2)
    tight = dataclasses.replace(RIGID, max_translation=0.01)
    assert refine_motion(surface, _visible(seen, normals), tight) is None  # a 2 cm move
    assert refine_motion(surface, _visible(seen, normals), DepthRefineConfig()) is None  # off


def _object(points_canonical: np.ndarray, rotation: np.ndarray, translation, scale: float):
    points = translation + scale * points_canonical @ rotation.T
    grasps = np.repeat(np.eye(4)[None], 3, axis=0)
    grasps[:, :3, 3] = points[:3]
    return InferenceObject(
        class_id=5, score=0.9, rotation=rotation, translation=np.asarray(translation, float),
        scale=scale, size=np.full(3, 0.5), points=points.astype(np.float32),
        points_canonical=points_canonical.astype(np.float32),
        point_grasp_success=np.ones(len(points), np.float32),
        grasps=Grasps(grasps.astype(np.float32), np.full(3, 0.05, np.float32), np.ones(3, np.float32)),
        peak_uv=np.array([80.0, 60.0]),
    )  # fmt: skip


def _render_depth(points: np.ndarray, shape=(120, 160)) -> np.ndarray:
    """A z-buffer of the points (nearest per pixel)."""
    depth = np.zeros(shape, np.float32)
    u = np.round(K[0, 0] * points[:, 0] / points[:, 2] + K[0, 2]).astype(int)
    v = np.round(K[1, 1] * points[:, 1] / points[:, 2] + K[1, 2]).astype(int)
    inside = (u >= 0) & (u < shape[1]) & (v >= 0) & (v < shape[0])
    for uu, vv, z in zip(u[inside], v[inside], points[inside, 2], strict=True):
        if depth[vv, uu] == 0 or z < depth[vv, uu]:
            depth[vv, uu] = z
    return depth


def test_refine_objects_moves_pose_points_and_grasps_together():
    canonical, _ = _box_surface(np.eye(4), 2000, seed=1)
    canonical = (canonical - [0.02, -0.01, 0.6]) / 0.15  # a canonical frame at unit scale
    rotation = Rotation.from_rotvec([0.1, 0.2, 0.0]).as_matrix()
    obj = _object(canonical, rotation, [0.02, -0.01, 0.6], 0.15)
    true = _motion(0.0, [0, 0, 1], [0.01, -0.006, 0.012])
    dense = _object(canonical, rotation, [0.02, -0.01, 0.6], 0.15).points.astype(np.float64)
    depth = _render_depth(dense @ true[:3, :3].T + true[:3, 3])
    (moved,) = refine_objects([obj], depth, K, dataclasses.replace(RIGID, mode="translation"))
    assert np.linalg.norm(moved.translation - obj.translation - true[:3, 3]) < 0.003
    expected = moved.translation + moved.scale * moved.points_canonical @ moved.rotation.T
    np.testing.assert_allclose(moved.points, expected, atol=1e-5)
    shift = moved.translation - obj.translation
    np.testing.assert_allclose(moved.grasp_poses[:, :3, 3], obj.grasp_poses[:, :3, 3] + shift,
                               atol=1e-5)  # fmt: skip
    assert refine_objects([obj], depth, K, DepthRefineConfig())[0] is obj  # mode none


def test_rigid_refine_objects_turns_pose_points_and_grasps_together():
    canonical, _ = _box_surface(np.eye(4), 2000, seed=1)
    canonical = (canonical - CENTRE) / 0.15
    rotation = Rotation.from_rotvec([0.1, 0.2, 0.0]).as_matrix()
    obj = _object(canonical, rotation, CENTRE, 0.15)
    true = _motion(5.0, [0, 1, 0], [0.008, -0.006, 0.01], CENTRE)
    seen = obj.points.astype(np.float64) @ true[:3, :3].T + true[:3, 3]
    (moved,) = refine_objects([obj], _render_depth(seen), K, RIGID)
    turn = Rotation.from_matrix(moved.rotation @ (true[:3, :3] @ rotation).T).magnitude()
    assert np.degrees(turn) < 1.0
    assert np.linalg.norm(moved.translation - (true[:3, :3] @ CENTRE + true[:3, 3])) < 0.003
    expected = moved.translation + moved.scale * moved.points_canonical @ moved.rotation.T
    np.testing.assert_allclose(moved.points, expected, atol=1e-5)
    # the grasps were at the first 3 points with the camera's axes: they stay on those points,
    # turned with the object
    np.testing.assert_allclose(moved.grasp_poses[:, :3, 3], moved.points[:3], atol=1e-5)
    dR = moved.rotation @ rotation.T
    np.testing.assert_allclose(moved.grasp_poses[:, :3, :3], np.repeat(dR[None], 3, 0), atol=1e-5)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match=r"refine\.mode must be one of"):
        DepthRefineConfig(mode="icp")
    with pytest.raises(ConfigError, match="min_distance <= max_distance"):
        DepthRefineConfig(mode="rigid", min_distance=0.05, max_distance=0.01)
    with pytest.raises(ConfigError, match=r"refine\.iterations must be an int, got 2\.5"):
        DepthRefineConfig(mode="rigid", iterations=2.5)
    with pytest.raises(ConfigError, match=r"refine\.max_distance must be a number, got None"):
        DepthRefineConfig(mode="rigid", max_distance=None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"unknown fields \['iteration'\]"):
        dataclass_from_config(DepthRefineConfig, {"iteration": 3}, "refine")
    cfg = compose_config("predict", ["refine.mode=rigid"])
    assert dataclass_from_config(DepthRefineConfig, cfg.refine, "refine").mode == "rigid"


def test_predictor_refines_its_detections(tiny_predictor, tiny_frame):
    """The same detections with the option on: moved, still well-formed, timed."""
    base = tiny_predictor.predict(tiny_frame.color, tiny_frame.depth, tiny_frame.intrinsics)
    refined_predictor = Predictor(
        tiny_predictor.net, tiny_predictor.autoencoder, train_camera=tiny_predictor.train_camera,
        **{k: v for k, v in tiny_predictor.decode_settings().items()},
        refine={"mode": "translation", "max_translation": 0.5, "max_distance": 0.2,
                "min_distance": 0.05},
    )  # fmt: skip
    with pytest.raises(ConfigError, match=r"refine\.mode must be one of"):
        Predictor(tiny_predictor.net, tiny_predictor.autoencoder, refine={"mode": "icp"})
    timings: dict[str, float] = {}
    refined = refined_predictor.predict(tiny_frame.color, tiny_frame.depth,
                                        tiny_frame.intrinsics, timings)  # fmt: skip
    assert base and len(refined) == len(base) and "refine" in timings
    assert [o.class_id for o in refined] == [o.class_id for o in base]
    moved = [np.linalg.norm(r.translation - b.translation) for r, b in zip(refined, base,
                                                                            strict=True)]  # fmt: skip
    assert max(moved) > 1e-4
    for r in refined:
        expected = r.translation + r.scale * r.points_canonical @ r.rotation.T
        np.testing.assert_allclose(r.points, expected, atol=1e-4)
