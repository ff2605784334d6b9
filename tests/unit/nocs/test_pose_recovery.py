"""scenegrasp.nocs.pose_recovery: Umeyama, RANSAC and recovery from a ray-cast box."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scenegrasp.nocs.frame import NocsFrame, NocsInstance
from scenegrasp.nocs.pose_recovery import (
    PoseRecoveryError,
    coord_extent_size,
    instance_points,
    recover_instance_pose,
    recover_pose,
    umeyama,
)

K = np.array([[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]])


def _similarity(rng: np.random.Generator) -> tuple[float, np.ndarray, np.ndarray]:
    R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    return float(rng.uniform(0.1, 0.5)), R, rng.uniform(-0.2, 0.2, 3) + np.array([0.0, 0.0, 0.8])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1))))


def test_umeyama_exact() -> None:
    rng = np.random.default_rng(0)
    src = rng.uniform(-0.5, 0.5, (50, 3))
    s, R, t = _similarity(rng)
    dst = s * src @ R.T + t
    s2, R2, t2 = umeyama(src, dst)
    assert s2 == pytest.approx(s, rel=1e-12)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    assert np.linalg.det(R2) == pytest.approx(1.0)


def test_umeyama_minimal_and_coplanar() -> None:
    rng = np.random.default_rng(1)
    src = rng.uniform(-0.5, 0.5, (3, 3))  # three points: the minimum
    s, R, t = _similarity(rng)
    s2, R2, _ = umeyama(src, s * src @ R.T + t)
    assert s2 == pytest.approx(s, rel=1e-10)
    np.testing.assert_allclose(R2, R, atol=1e-10)
    planar = np.c_[rng.uniform(-0.5, 0.5, (20, 2)), np.zeros(20)]
    s3, R3, _ = umeyama(planar, s * planar @ R.T + t)
    np.testing.assert_allclose(R3, R, atol=1e-10)
    assert s3 == pytest.approx(s, rel=1e-10)


def test_umeyama_without_scale() -> None:
    rng = np.random.default_rng(2)
    src = rng.uniform(-0.5, 0.5, (30, 3))
    _, R, t = _similarity(rng)
    s2, R2, t2 = umeyama(src, src @ R.T + t, with_scale=False)
    assert s2 == 1.0
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


def test_umeyama_reflection_gives_a_proper_rotation() -> None:
    """A mirrored target: plain SVD would return the reflection diag(1, 1, -1); Umeyama's
    correction flips the weakest axis instead, so the thin z extent gives R = identity."""
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    src = corners * [0.4, 0.3, 0.01]  # diagonal covariance, weakest along z
    dst = src * [1.0, 1.0, -1.0]
    assert np.linalg.det(np.linalg.svd(dst.T @ src)[0]) * np.linalg.det(
        np.linalg.svd(dst.T @ src)[2]
    ) == pytest.approx(-1.0)
    s, R, _ = umeyama(src, dst)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    assert 0.99 < s < 1.0  # slightly shrunk: the z spread cannot be matched


@pytest.mark.parametrize(
    ("src", "pattern"),
    [
        (np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0]), "collinear"),
        (np.ones((10, 3)), "collinear or coincident"),
        (np.zeros((2, 3)), "at least 3"),
        (np.zeros((5, 2)), r"\(N, 3\)"),
        (np.full((5, 3), np.nan), "NaN"),
    ],
)
def test_umeyama_degenerate(src: np.ndarray, pattern: str) -> None:
    with pytest.raises(PoseRecoveryError, match=pattern):
        umeyama(src, src + 1.0)


def test_umeyama_collapsed_target() -> None:
    src = np.random.default_rng(4).normal(size=(10, 3))
    with pytest.raises(PoseRecoveryError, match="collapse"):
        umeyama(src, np.zeros((10, 3)))


def _noisy_outliers(seed: int, n: int = 400, outlier_fraction: float = 0.3) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    src = rng.uniform(-0.3, 0.3, (n, 3)) * [0.5, 1.0, 0.7]
    s, R, t = _similarity(rng)
    dst = s * src @ R.T + t + rng.normal(scale=0.001, size=(n, 3))
    bad = rng.random(n) < outlier_fraction
    offsets = rng.normal(size=(int(bad.sum()), 3))
    offsets *= rng.uniform(0.02, 0.1, (len(offsets), 1)) / np.linalg.norm(offsets, axis=1)[:, None]
    dst[bad] += offsets
    return {"src": src, "dst": dst, "s": s, "R": R, "t": t, "bad": bad}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ransac_with_noise_and_outliers(seed: int) -> None:
    case = _noisy_outliers(seed)
    assert case["bad"].mean() > 0.25
    fit = recover_pose(case["src"], case["dst"], rng=np.random.default_rng(seed))
    assert _angle_deg(fit.rotation, case["R"]) < 0.5
    assert np.linalg.norm(fit.translation - case["t"]) < 0.001
    assert fit.scale == pytest.approx(case["s"], rel=0.01)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    # Nearly every outlier is rejected (a few land within the threshold by chance).
    assert fit.inliers[case["bad"]].mean() < 0.1
    assert fit.inliers[~case["bad"]].mean() > 0.99
    assert fit.rmse < 0.003
    # Plain least squares on the same data is far off: the test needs the robust fit.
    _, R_ls, t_ls = umeyama(case["src"], case["dst"])
    assert np.linalg.norm(t_ls - case["t"]) > 0.002 or _angle_deg(R_ls, case["R"]) > 0.5


@pytest.mark.parametrize("seed", [0, 3, 6])
def test_ransac_with_gross_outliers(seed: int) -> None:
    """45 % of the targets anywhere in a 2 m cube (depth from other surfaces): a hypothesis
    score that is not truncated (plain squared error) is dominated by them and fails."""
    rng = np.random.default_rng(seed)
    src = rng.uniform(-0.3, 0.3, (400, 3))
    s, R, t = _similarity(rng)
    dst = s * src @ R.T + t + rng.normal(scale=0.001, size=src.shape)
    bad = rng.random(len(src)) < 0.45
    dst[bad] = rng.uniform(-1.0, 1.0, (int(bad.sum()), 3)) + np.array([0.0, 0.0, 1.0])
    fit = recover_pose(src, dst, rng=np.random.default_rng(0))
    assert _angle_deg(fit.rotation, R) < 0.5
    assert np.linalg.norm(fit.translation - t) < 0.001


def test_ransac_is_deterministic_given_the_rng() -> None:
    case = _noisy_outliers(5)
    a = recover_pose(case["src"], case["dst"], rng=np.random.default_rng(3))
    b = recover_pose(case["src"], case["dst"], rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a.rotation, b.rotation)
    np.testing.assert_array_equal(a.inliers, b.inliers)


def test_ransac_known_scale_is_held() -> None:
    case = _noisy_outliers(6)
    fit = recover_pose(
        case["src"], case["dst"], rng=np.random.default_rng(0), known_scale=case["s"]
    )
    assert fit.scale == case["s"]
    assert _angle_deg(fit.rotation, case["R"]) < 0.5
    assert np.linalg.norm(fit.translation - case["t"]) < 0.001


def test_ransac_degenerate_inputs() -> None:
    rng = np.random.default_rng(0)
    line = np.outer(np.linspace(-0.5, 0.5, 50), [1.0, 0.5, 0.2])
    with pytest.raises(PoseRecoveryError, match="degenerate"):
        recover_pose(line, line + 1.0, rng=rng)
    with pytest.raises(PoseRecoveryError, match="at least 4"):
        recover_pose(np.eye(3), np.eye(3), rng=rng)
    with pytest.raises(ValueError, match="known_scale"):
        recover_pose(np.eye(4, 3), np.eye(4, 3), rng=rng, known_scale=-1.0)


def test_ransac_no_consistent_fit() -> None:
    rng = np.random.default_rng(0)
    src = rng.uniform(-0.5, 0.5, (40, 3))
    with pytest.raises(PoseRecoveryError, match="inliers"):
        recover_pose(src, rng.uniform(-5, 5, (40, 3)), rng=rng, inlier_threshold_m=1e-6)


def _box_frame(render: Any, helpers: Any, rng: np.random.Generator) -> tuple[NocsFrame, Any]:
    size = helpers.unit_size([0.5, 0.9, 0.4])
    box = helpers.Box(
        inst_id=1,
        rotation=helpers.random_rotation(rng),
        translation=np.array([0.04, -0.03, 0.75]),
        scale=0.28,
        size=size,
    )
    depth, mask, coord = render(K, (480, 640), [box])
    depth, coord = helpers.quantise(depth, coord)  # what the PNG files keep
    frame = NocsFrame(
        color=np.zeros((480, 640, 3), np.uint8),
        depth=depth,
        mask=mask,
        coord=coord,
        intrinsics=K,
        instances=[NocsInstance(inst_id=1, class_id=3, model_id="box", synset="02942699")],
        frame_id="test/00000/0000",
    )
    return frame, box


@pytest.mark.parametrize("seed", [0, 1])
def test_recover_rendered_box(render: Any, helpers: Any, seed: int) -> None:
    frame, box = _box_frame(render, helpers, np.random.default_rng(seed))
    assert np.count_nonzero(frame.mask == 1) > 5000
    fit = recover_instance_pose(frame, 1, np.random.default_rng(0))
    assert _angle_deg(fit.rotation, box.rotation) < 1.0
    assert np.linalg.norm(fit.translation - box.translation) < 0.002
    assert fit.scale == pytest.approx(box.scale, rel=0.01)
    assert fit.inlier_ratio > 0.99
    # The pose reprojects the canonical points onto the back-projected depth.
    coord, cam, _ = instance_points(frame, 1)
    pred = fit.translation + fit.scale * coord @ fit.rotation.T
    assert np.median(np.linalg.norm(pred - cam, axis=1)) < 0.001
    # Three faces are visible, so the coord extents reach the full box.
    np.testing.assert_allclose(coord_extent_size(coord), box.size, atol=2.5 / 255)


def test_backprojection_convention() -> None:
    """x = (u - cx) z / fx with u the column, pixel centres at integer coordinates."""
    depth = np.zeros((480, 640), np.float32)
    depth[100, 400] = 2.0
    mask = np.full((480, 640), 255, np.uint8)
    mask[100, 400] = 1
    coord = np.full((480, 640, 3), np.nan, np.float32)
    coord[100, 400] = 0.1
    frame = NocsFrame(
        color=np.zeros((480, 640, 3), np.uint8),
        depth=depth,
        mask=mask,
        coord=coord,
        intrinsics=K,
        instances=[NocsInstance(inst_id=1, class_id=1, model_id="m", synset="02876657")],
    )
    _, cam, pix = instance_points(frame, 1, min_pixels=1)
    np.testing.assert_allclose(
        cam[0], [(400 - 319.5) * 2.0 / 577.5, (100 - 239.5) * 2.0 / 577.5, 2.0], rtol=1e-6
    )
    np.testing.assert_array_equal(pix[0], [100, 400])


def test_too_few_pixels_names_frame_and_instance(render: Any, helpers: Any) -> None:
    frame, _ = _box_frame(render, helpers, np.random.default_rng(0))
    rows, cols = np.nonzero(frame.mask == 1)
    frame.mask[rows[5:], cols[5:]] = 255
    with pytest.raises(PoseRecoveryError, match=r"frame test/00000/0000, instance 1: only 5"):
        recover_instance_pose(frame, 1)
    fit = recover_instance_pose(frame, 1, min_pixels=4)  # 5 exact points are enough
    assert fit.num_inliers == 5
    with pytest.raises(PoseRecoveryError, match="instance 2: only 0"):
        recover_instance_pose(frame, 2)
    frame.coord = None
    with pytest.raises(PoseRecoveryError, match="no NOCS map"):
        recover_instance_pose(frame, 1)
