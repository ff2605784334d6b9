"""Rotation heads of the scene network: encodings, projections, degenerate inputs, gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from scenegrasp.encoding.rotation import (
    ROTATION_REPRESENTATIONS,
    nearest_rotation_quaternion,
    nearest_rotation_svd,
    quaternion_to_matrix,
    rotation_channels,
    rotation_from_6d,
    rotation_from_output,
    rotation_to_output,
)

# (representation, onnx_safe): every decoding path.
PATHS = [("9d", False), ("9d", True), ("6d", False)]


def _rotations(n: int, seed: int = 0, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    return torch.as_tensor(Rotation.random(n, random_state=seed).as_matrix(), dtype=dtype)


def _degenerate_9d(n: int, gen: torch.Generator) -> torch.Tensor:
    """(n, 9) raw 9d outputs: Gaussian, tiny, huge, rank 1 and 2, zero, reflections."""
    g = torch.randn(n, 3, 3, generator=gen, dtype=torch.float64)
    k = n // 10
    g[:k] *= 1e-6
    g[k : 2 * k] *= 1e6
    u, v = g[2 * k : 3 * k, :, :1], g[2 * k : 3 * k, :1, :]
    g[2 * k : 3 * k] = u @ v  # rank 1
    g[3 * k : 4 * k, 2] = g[3 * k : 4 * k, 0] + g[3 * k : 4 * k, 1]  # rank 2
    g[4 * k : 4 * k + 5] = 0.0
    rot = _rotations(k, seed=1)
    g[5 * k : 6 * k] = -rot  # reflection, nearest rotation not unique
    g[6 * k : 7 * k] = rot * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    g[7 * k : 8 * k] = -(rot + 1e-3 * g[7 * k : 8 * k])
    return g.reshape(n, 9)


def _degenerate_6d(n: int, gen: torch.Generator) -> torch.Tensor:
    """(n, 6) raw 6d outputs: Gaussian, tiny, huge, zero c1, (nearly) parallel c2, zeros."""
    g = torch.randn(n, 6, generator=gen, dtype=torch.float64)
    k = n // 10
    g[:k] *= 1e-6
    g[k : 2 * k] *= 1e6
    g[2 * k : 3 * k, :3] = 0.0
    g[3 * k : 4 * k, 3:] = -2.5 * g[3 * k : 4 * k, :3]  # exactly parallel
    g[4 * k : 5 * k, 3:] = g[4 * k : 5 * k, :3] * (1 + 1e-7 * g[4 * k : 5 * k, 3:])
    g[5 * k : 5 * k + 5] = 0.0
    g[6 * k : 7 * k, 3:] = 0.0
    g[7 * k : 8 * k, :3] = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)  # e_x edge case
    g[7 * k : 8 * k, 3:] = torch.tensor([3.0, 0.0, 0.0], dtype=torch.float64)
    return g


def _raw(representation: str, n: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return _degenerate_9d(n, gen) if representation == "9d" else _degenerate_6d(n, gen)


def _assert_rotations(r: torch.Tensor, atol: float) -> None:
    assert torch.isfinite(r).all()
    eye = torch.eye(3, dtype=r.dtype).expand_as(r)
    assert (r.mT @ r - eye).abs().max() < atol
    assert (torch.linalg.det(r) - 1).abs().max() < atol


def test_channels_and_errors():
    assert ROTATION_REPRESENTATIONS == ("9d", "6d")
    assert rotation_channels("9d") == 9 and rotation_channels("6d") == 6
    with pytest.raises(ValueError, match=r"'9d', '6d'.*'quat'"):
        rotation_channels("quat")
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        rotation_from_output(torch.zeros(4, 9), "6d")
    with pytest.raises(ValueError, match="must be one of"):
        rotation_from_output(torch.zeros(4, 9), "3d")
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        rotation_to_output(torch.zeros(4, 9), "9d")


def test_encodings_layout():
    r = _rotations(3)
    assert torch.equal(rotation_to_output(r, "9d")[:, 3 * 1 + 2], r[:, 1, 2])  # row-major
    six = rotation_to_output(r, "6d")
    assert torch.equal(six[:, :3], r[:, :, 0]) and torch.equal(six[:, 3:], r[:, :, 1])


@pytest.mark.parametrize(("representation", "onnx_safe"), PATHS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_round_trip(representation, onnx_safe, dtype):
    r = _rotations(500, seed=2, dtype=dtype)
    raw = rotation_to_output(r, representation)
    assert raw.shape == (500, rotation_channels(representation))
    back = rotation_from_output(raw, representation, onnx_safe=onnx_safe)
    assert back.dtype == dtype
    tol = 1e-12 if dtype == torch.float64 else 2e-6
    assert (back - r).abs().max() < tol


@pytest.mark.parametrize(("representation", "onnx_safe"), PATHS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_always_a_rotation(representation, onnx_safe, dtype):
    raw = _raw(representation, 1000, seed=3).to(dtype)
    r = rotation_from_output(raw, representation, onnx_safe=onnx_safe)
    assert r.shape == (1000, 3, 3)
    _assert_rotations(r, 1e-10 if dtype == torch.float64 else 1e-5)


@pytest.mark.parametrize(("representation", "onnx_safe"), PATHS)
def test_leading_dims_and_empty(representation, onnx_safe):
    c = rotation_channels(representation)
    raw = torch.randn(2, 3, 4, c, dtype=torch.float64)
    r = rotation_from_output(raw, representation, onnx_safe=onnx_safe)
    assert r.shape == (2, 3, 4, 3, 3)
    flat = rotation_from_output(raw.reshape(-1, c), representation, onnx_safe=onnx_safe)
    assert torch.allclose(r.reshape(-1, 3, 3), flat, atol=1e-12)
    single = rotation_from_output(raw[1, 2, 3], representation, onnx_safe=onnx_safe)
    assert single.shape == (3, 3) and torch.allclose(single, r[1, 2, 3], atol=1e-12)
    assert rotation_from_output(torch.zeros(0, c), representation, onnx_safe).shape == (0, 3, 3)


def test_svd_is_the_polar_factor_for_positive_det():
    m = _rotations(200, seed=4) + 0.3 * torch.randn(200, 3, 3, dtype=torch.float64)
    m = m[torch.linalg.det(m) > 0]
    expected = np.stack([polar(x)[0] for x in m.numpy()])
    assert np.abs(nearest_rotation_svd(m).numpy() - expected).max() < 1e-12


def test_svd_matches_kabsch_incl_reflections():
    # Kabsch minimises sum |a_i - R b_i|^2 = const - 2 tr(R^T sum a_i b_i^T); with b_i = e_i and
    # a_i = M[:, i] that is the nearest rotation to M.
    m = torch.randn(200, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    assert (torch.linalg.det(m) < 0).sum() > 50
    r = nearest_rotation_svd(m).numpy()
    for mi, ri in zip(m.numpy(), r):
        kabsch = Rotation.align_vectors(mi.T, np.eye(3))[0].as_matrix()
        assert np.abs(ri - kabsch).max() < 1e-9


def test_svd_is_no_farther_than_any_rotation():
    m = torch.randn(20, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(6))
    best = nearest_rotation_svd(m)
    candidates = _rotations(20000, seed=7)
    d_best = (best - m).square().sum(dim=(-2, -1))
    for i in range(len(m)):
        d_all = (candidates - m[i]).square().sum(dim=(-2, -1))
        assert d_best[i] <= d_all.min() + 1e-12
        local = best[i] @ _small_rotations(200, 1e-3, seed=i)
        assert d_best[i] <= (local - m[i]).square().sum(dim=(-2, -1)).min() + 1e-12


def _small_rotations(n: int, angle: float, seed: int) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    vec = rng.normal(size=(n, 3))
    vec *= angle / np.linalg.norm(vec, axis=1, keepdims=True)
    return torch.as_tensor(Rotation.from_rotvec(vec).as_matrix())


def test_svd_denoises_better_than_gram_schmidt():
    r = _rotations(500, seed=8)
    noisy = r + 0.05 * torch.randn(500, 3, 3, dtype=torch.float64)
    svd_err = (nearest_rotation_svd(noisy) - r).square().sum(dim=(-2, -1)).mean()
    six = torch.cat((noisy[..., :, 0], noisy[..., :, 1]), dim=-1)
    gs_err = (rotation_from_6d(six) - r).square().sum(dim=(-2, -1)).mean()
    assert svd_err < 0.8 * gs_err
    # and the projection is the closest rotation to the noisy matrix, so closer than GS's.
    d_svd = (nearest_rotation_svd(noisy) - noisy).square().sum(dim=(-2, -1))
    d_gs = (rotation_from_6d(six) - noisy).square().sum(dim=(-2, -1))
    assert (d_svd <= d_gs + 1e-12).all()


@pytest.mark.parametrize(("noise", "dtype", "tol"), [
    (0.3, torch.float64, 1e-10),
    (0.3, torch.float32, 2e-5),
    (0.05, torch.float32, 2e-5),
])  # fmt: skip
def test_onnx_safe_matches_svd(noise, dtype, tol):
    r = _rotations(2000, seed=9)
    m = r + noise * torch.randn(2000, 3, 3, dtype=torch.float64)
    reference = nearest_rotation_svd(m)
    got = nearest_rotation_quaternion(m.to(dtype)).double()
    assert (got - reference).abs().max() < tol


@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-10), (torch.float32, 2e-5)])
def test_onnx_safe_matches_svd_on_reflections(dtype, tol):
    m = torch.randn(5000, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(10))
    _, s, _ = torch.linalg.svd(m)
    gap = (s[:, 1] + torch.linalg.det(m).sign() * s[:, 2]) / m.flatten(1).norm(dim=1)
    m = m[gap > 0.01]  # well-conditioned (see the module docstring)
    assert (torch.linalg.det(m) < 0).sum() > 1000
    got = nearest_rotation_quaternion(m.to(dtype)).double()
    assert (got - nearest_rotation_svd(m)).abs().max() < tol


def test_quaternion_to_matrix_matches_scipy():
    rot = Rotation.random(50, random_state=11)
    xyzw = rot.as_quat()
    wxyz = torch.as_tensor(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1))
    assert np.abs(quaternion_to_matrix(wxyz).numpy() - rot.as_matrix()).max() < 1e-12


@pytest.mark.parametrize(("representation", "onnx_safe"), PATHS)
def test_gradients_finite_everywhere(representation, onnx_safe):
    raw = _raw(representation, 500, seed=12).float()
    r_exact = rotation_to_output(_rotations(50, seed=13, dtype=torch.float32), representation)
    raw = torch.cat((raw, r_exact)).requires_grad_()
    weights = torch.randn(len(raw), 3, 3)
    loss = (rotation_from_output(raw, representation, onnx_safe=onnx_safe) * weights).sum()
    loss.backward()
    assert raw.grad is not None and torch.isfinite(raw.grad).all()


@pytest.mark.parametrize(("representation", "onnx_safe"), PATHS)
def test_gradcheck(representation, onnx_safe):
    c = rotation_channels(representation)
    generic = torch.randn(6, c, dtype=torch.float64)
    exact = rotation_to_output(_rotations(3, seed=14), representation)  # repeated singular values
    for raw in (generic, exact):
        assert torch.autograd.gradcheck(
            lambda x: rotation_from_output(x, representation, onnx_safe=onnx_safe),
            (raw.clone().requires_grad_(),),
        )


def test_svd_backward_at_exact_rotations_matches_finite_differences():
    # At R itself the generic SVD backward divides by s_i^2 - s_j^2 = 0; ours is the true one:
    # d proj(R + t E)/dt at t = 0 is the tangent part R skew(R^T E).
    r = _rotations(4, seed=15).requires_grad_()
    e = torch.randn(4, 3, 3, dtype=torch.float64)
    (nearest_rotation_svd(r) * e).sum().backward()
    rt_e = r.detach().mT @ e
    expected = r.detach() @ (rt_e - rt_e.mT) / 2
    assert r.grad is not None and torch.allclose(r.grad, expected, atol=1e-12)


@pytest.mark.filterwarnings("ignore")
def test_onnx_safe_path_traces_without_linalg():
    def decode(raw: torch.Tensor) -> torch.Tensor:
        return rotation_from_output(raw, "9d", onnx_safe=True)

    traced = torch.jit.trace(decode, torch.randn(5, 9))
    kinds = {node.kind() for node in traced.graph.nodes()}
    assert not any("linalg" in k or "svd" in k for k in kinds), kinds
    raw = torch.randn(7, 9)
    assert torch.equal(traced(raw), decode(raw))
