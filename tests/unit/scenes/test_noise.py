"""Statistical checks of the depth-sensor noise model on synthetic planes, steps and ramps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scenegrasp.geometry.camera import Intrinsics
from scenegrasp.scenes.noise import DepthNoiseConfig, apply_depth_noise

H, W = 240, 320
INTR = Intrinsics(fx=260.0, fy=260.0, cx=159.5, cy=119.5, width=W, height=H)
QUIET = DepthNoiseConfig(
    axial_base=0.0,
    axial_quad=0.0,
    lateral_px=0.0,
    edge_dropout=0.0,
    grazing_dropout_deg=90.0,
    random_dropout=0.0,
)


def _cfg(**kw) -> DepthNoiseConfig:
    return dataclasses.replace(QUIET, **kw)


def _noise(depth, seed=0, cfg=QUIET, **kw):
    return apply_depth_noise(depth, np.random.default_rng(seed), cfg, **kw)


@pytest.mark.parametrize("z", [0.5, 1.0, 2.0, 3.5])
def test_axial_sigma_follows_the_quadratic_model(z):
    cfg = _cfg(axial_base=0.0012, axial_quad=0.0019)
    out = _noise(np.full((H, W), z, np.float32), cfg=cfg)
    expected = 0.0012 + 0.0019 * (z - 0.4) ** 2
    err = out.astype(np.float64) - z
    assert abs(err.mean()) < 4 * expected / np.sqrt(err.size)  # unbiased
    assert abs(err.std() / expected - 1.0) < 0.03  # 76800 samples: ~0.3% standard error
    np.testing.assert_allclose(cfg.axial_sigma(z), expected)


def test_default_noise_grows_with_depth():
    stds = [
        (_noise(np.full((H, W), z, np.float32), cfg=DepthNoiseConfig(lateral_px=0.0)) - z)[
            60:180, 80:240
        ].std()
        for z in (0.6, 1.5, 3.0)
    ]
    assert stds[0] < stds[1] < stds[2]


def test_zeros_stay_zeros_and_output_is_clean():
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.3, 3.9, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.2] = 0.0
    out = _noise(depth, cfg=DepthNoiseConfig(axial_quad=0.2))  # huge noise: many pushed <= 0
    assert out.dtype == np.float32 and out.shape == (H, W) and out is not depth
    assert np.all(out[depth == 0] == 0)
    assert np.all(np.isfinite(out)) and out.min() >= 0.0
    read = out > 0
    assert np.all((out[read] >= 0.2) & (out[read] <= 4.0))


def test_range_limits_remove_readings():
    depth = np.tile(np.linspace(0.05, 5.0, W, dtype=np.float32), (H, 1))
    out = _noise(depth)
    inside = (depth >= 0.2) & (depth <= 4.0)
    np.testing.assert_array_equal(out[inside], depth[inside])
    assert np.all(out[~inside] == 0)


def test_random_dropout_fraction():
    out = _noise(np.full((H, W), 1.0, np.float32), cfg=_cfg(random_dropout=0.1))
    assert abs((out == 0).mean() - 0.1) < 0.005


def test_depth_steps_are_dropped_on_both_sides_only():
    depth = np.full((H, W), 1.0, np.float32)
    depth[:, 160:] = 0.8  # a 0.2 m step between columns 159 and 160
    depth[:, 60:] += 0.005  # a 5 mm step: not a discontinuity
    out = _noise(depth, cfg=_cfg(edge_dropout=1.0))
    assert np.all(out[:, 159:161] == 0)
    assert np.all(out[:, :159] > 0) and np.all(out[:, 161:] > 0)
    half = _noise(depth, cfg=_cfg(edge_dropout=0.5))
    assert abs((half[:, 159:161] == 0).mean() - 0.5) < 0.08
    assert np.all(half[:, :159] > 0) and np.all(half[:, 161:] > 0)


def test_pixels_next_to_missing_readings_are_edges():
    depth = np.full((H, W), 1.0, np.float32)
    depth[100:110, 100:110] = 0.0
    out = _noise(depth, cfg=_cfg(edge_dropout=1.0))
    assert np.all(out[99, 100:110] == 0) and np.all(out[100:110, 110] == 0)
    assert np.count_nonzero(out == 0) == 100 + 40


def _normals_at_angle(angle_deg: float, intrinsics: Intrinsics | None) -> np.ndarray:
    """(H, W, 3) unit normals making ``angle_deg`` with each pixel's reversed view ray."""
    if intrinsics is None:
        ray = np.broadcast_to([0.0, 0.0, 1.0], (H, W, 3))
    else:
        v, u = np.mgrid[0:H, 0:W].astype(np.float64)
        ray = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones((H, W))], -1)
        ray = ray / np.linalg.norm(ray, axis=-1, keepdims=True)
    side = np.cross(ray, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side, axis=-1, keepdims=True)
    a = np.radians(angle_deg)
    return (-np.cos(a) * ray + np.sin(a) * side).astype(np.float32)


@pytest.mark.parametrize("intrinsics", [INTR, None])
def test_grazing_surfaces_are_dropped(intrinsics):
    depth = np.full((H, W), 1.5, np.float32)
    cfg = _cfg(grazing_dropout_deg=80.0)
    steep = _noise(
        depth, cfg=cfg, normals=_normals_at_angle(84.0, intrinsics), intrinsics=intrinsics
    )
    assert np.all(steep == 0)
    mild = _noise(
        depth, cfg=cfg, normals=_normals_at_angle(76.0, intrinsics), intrinsics=intrinsics
    )
    np.testing.assert_array_equal(mild, depth)
    # zero normals (no surface information) are never dropped
    np.testing.assert_array_equal(_noise(depth, cfg=cfg, normals=np.zeros((H, W, 3))), depth)


def test_grazing_test_sums_like_einsum():
    """The column-wise dot products sum in einsum's order: the same dropout, bit for bit."""
    from scenegrasp.scenes.noise import _grazing, _unit_rays

    normals = np.random.default_rng(3).normal(size=(H, W, 3)).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    normals[:10] = 0.0
    n = normals.reshape(-1, 3)
    cos = -np.einsum("ij,ij->i", n, np.ascontiguousarray(_unit_rays(INTR).T))
    limit = np.float32(np.cos(np.radians(75.0)))
    expected = (np.einsum("ij,ij->i", n, n) > 0.25) & (cos < limit)
    np.testing.assert_array_equal(_grazing(normals, INTR, 75.0).reshape(-1), expected)


@pytest.mark.parametrize("axis", [0, 1])
def test_lateral_jitter_moves_about_a_third_of_the_pixels_per_axis(axis):
    # a ramp along one axis shows the resampling offsets along that axis
    ramp = (1.0 + 0.001 * np.mgrid[0:H, 0:W][axis]).astype(np.float32)
    out = _noise(ramp, cfg=_cfg(lateral_px=0.5))
    shift = np.rint((out.astype(np.float64) - ramp) / 0.001)[5:-5, 5:-5]
    # P(|round(N(0, 0.5^2))| >= 1) = 2 (1 - Phi(1)) = 0.3173
    assert abs(np.mean(shift != 0) - 0.3173) < 0.01
    assert np.abs(shift).max() <= 4 and abs(shift.mean()) < 0.01
    assert np.all(np.isin(out, ramp))  # nearest resampling: no interpolated depths


def test_same_seed_same_output_and_disabled_is_a_copy():
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.3, 3.0, (H, W)).astype(np.float32)
    normals = _normals_at_angle(50.0, INTR)
    cfg = DepthNoiseConfig()
    a = apply_depth_noise(depth, np.random.default_rng(7), cfg, normals, INTR)
    b = apply_depth_noise(depth, np.random.default_rng(7), cfg, normals, INTR)
    c = apply_depth_noise(depth, np.random.default_rng(8), cfg, normals, INTR)
    np.testing.assert_array_equal(a, b)
    assert np.mean(a != c) > 0.5
    off = apply_depth_noise(depth, np.random.default_rng(7), DepthNoiseConfig(enabled=False))
    np.testing.assert_array_equal(off, depth)
    assert off is not depth and not np.shares_memory(off, depth)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("axial_base", -0.001, "standard deviation"),
        ("axial_quad", -1.0, "standard deviation"),
        ("lateral_px", -0.5, "standard deviation"),
        ("edge_dropout", 1.5, "probability"),
        ("random_dropout", -0.1, "probability"),
        ("edge_jump", 0.0, "edge_jump"),
        ("grazing_dropout_deg", 120.0, "grazing_dropout_deg"),
        ("max_range", 0.1, "min_range < max_range"),
        ("axial_z0", float("nan"), "finite"),
    ],
)
def test_invalid_config_is_rejected(field, value, match):
    with pytest.raises(ValueError, match=match):
        DepthNoiseConfig(**{field: value})
    cfg = DepthNoiseConfig()
    setattr(cfg, field, value)  # mutated after construction: caught when used
    with pytest.raises(ValueError, match=match):
        apply_depth_noise(np.ones((4, 4), np.float32), np.random.default_rng(0), cfg)


def test_invalid_inputs_are_rejected():
    rng = np.random.default_rng(0)
    cfg = DepthNoiseConfig()
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        apply_depth_noise(np.ones((4, 4, 1)), rng, cfg)
    with pytest.raises(ValueError, match="finite and >= 0"):
        apply_depth_noise(np.full((4, 4), -1.0), rng, cfg)
    with pytest.raises(ValueError, match="finite and >= 0"):
        apply_depth_noise(np.full((4, 4), np.nan), rng, cfg)
    with pytest.raises(ValueError, match="normals"):
        apply_depth_noise(np.ones((4, 4)), rng, cfg, normals=np.zeros((4, 4)))
    with pytest.raises(ValueError, match="intrinsics"):
        apply_depth_noise(np.ones((4, 4)), rng, cfg, intrinsics=INTR)
