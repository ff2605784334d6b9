"""The NOCS-map fit: Umeyama on exact data, RANSAC through outliers, a rendered box end to end."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scenegrasp.encoding.nocs_fit import (
    NocsFitConfig,
    fit_detections,
    fit_similarity,
    umeyama_weighted,
)

K = torch.tensor([[150.0, 0.0, 40.0], [0.0, 150.0, 32.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def _rotation(seed: int) -> torch.Tensor:
    q, _ = torch.linalg.qr(torch.randn(3, 3, generator=torch.Generator().manual_seed(seed),
                                       dtype=torch.float64))  # fmt: skip
    return q * torch.linalg.det(q).sign()


def test_umeyama_recovers_an_exact_similarity() -> None:
    gen = torch.Generator().manual_seed(0)
    src = torch.rand(2, 50, 3, generator=gen, dtype=torch.float64) - 0.5
    R = torch.stack((_rotation(1), _rotation(2)))
    t = torch.tensor([[0.1, -0.2, 0.8], [0.0, 0.05, 0.6]], dtype=torch.float64)
    s = torch.tensor([0.2, 0.35], dtype=torch.float64)
    dst = t[:, None] + s[:, None, None] * src @ R.transpose(-1, -2)
    fit = umeyama_weighted(src, dst, torch.ones(2, 50, dtype=torch.float64))
    torch.testing.assert_close(fit.rotation, R, atol=1e-10, rtol=0)
    torch.testing.assert_close(fit.translation, t, atol=1e-10, rtol=0)
    torch.testing.assert_close(fit.scale, s, atol=1e-10, rtol=0)
    assert fit.valid.all()
    # zero weight on half the points changes nothing; no weight at all is invalid
    w = torch.ones(2, 50, dtype=torch.float64)
    w[:, ::2] = 0
    torch.testing.assert_close(umeyama_weighted(src, dst, w).rotation, R, atol=1e-10, rtol=0)
    assert not umeyama_weighted(src, dst, torch.zeros(2, 50, dtype=torch.float64)).valid.any()


def test_ransac_ignores_a_third_of_outliers() -> None:
    gen = torch.Generator().manual_seed(3)
    src = torch.rand(1, 90, 3, generator=gen, dtype=torch.float64) - 0.5
    R, t, s = _rotation(4), torch.tensor([0.05, 0.0, 0.7], dtype=torch.float64), 0.25
    dst = t + s * src @ R.T
    dst[:, :30] += torch.rand(1, 30, 3, generator=gen, dtype=torch.float64) * 0.3 + 0.05
    mask = torch.ones(1, 90, dtype=torch.bool)
    fit = fit_similarity(src, dst, mask, torch.tensor([0.01], dtype=torch.float64),
                         NocsFitConfig(hypotheses=64))  # fmt: skip
    assert fit.valid.item()
    torch.testing.assert_close(fit.rotation[0], R, atol=1e-8, rtol=0)
    assert fit.scale.item() == pytest.approx(s, abs=1e-8)
    # with no inlier budget the fit is refused rather than guessed
    few = torch.zeros(1, 90, dtype=torch.bool)
    few[0, :5] = True
    assert not fit_similarity(src, dst, few, torch.tensor([0.01], dtype=torch.float64),
                              NocsFitConfig()).valid.any()  # fmt: skip


def _render_box(R: torch.Tensor, t: torch.Tensor, scale: float, h: int = 64, w: int = 80):
    """Depth and NOCS map of a box of unit diagonal (half extents in proportion 5 : 6 : 4) by
    ray casting it pixel by pixel: the slow, independent reference."""
    half = np.array([0.25, 0.3, 0.2])
    half = half / (2 * np.linalg.norm(half))
    Rn, tn = R.numpy(), t.numpy()
    depth = np.zeros((h, w))
    nocs = np.zeros((3, h, w))
    Kn = K.numpy()
    for v in range(h):
        for u in range(w):
            ray = np.linalg.solve(Kn, [u, v, 1.0])
            # ray in the canonical frame: p(l) = (R^T (l ray - t)) / scale
            o = Rn.T @ (-tn) / scale
            d = Rn.T @ ray / scale
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (-half - o) / d, (half - o) / d
            near = np.nanmax(np.minimum(t1, t2))
            far = np.nanmin(np.maximum(t1, t2))
            if near < far and near > 0:
                depth[v, u] = near * ray[2]
                nocs[:, v, u] = o + near * d
    return torch.from_numpy(depth), torch.from_numpy(nocs)


def test_a_rendered_box_is_fitted_from_its_nocs_map_and_depth() -> None:
    R = _rotation(7)
    t = torch.tensor([0.02, -0.01, 0.6], dtype=torch.float64)
    scale = 0.3
    depth, nocs = _render_box(R, t, scale)
    segmentation = torch.zeros(7, *depth.shape, dtype=torch.float64)
    segmentation[3] = (depth > 0).double()  # class 3 wherever the box is
    centre = K @ t
    peak = torch.tensor([[int(centre[1] / centre[2]), int(centre[0] / centre[2])]])
    # the pose head's hints are rough: 3 cm off in depth, 20 % off in scale
    fit = fit_detections(
        torch.tensor([3]), peak, (t + torch.tensor([0.0, 0.0, 0.03], dtype=torch.float64))[None],
        torch.tensor([scale * 1.2], dtype=torch.float64), segmentation, nocs, depth, K,
    )  # fmt: skip
    assert fit.valid.item()
    torch.testing.assert_close(fit.rotation[0], R, atol=1e-6, rtol=0)
    torch.testing.assert_close(fit.translation[0], t, atol=1e-6, rtol=0)
    assert fit.scale.item() == pytest.approx(scale, abs=1e-6)
    # another class at the peak: no pixels, no fit
    other = fit_detections(torch.tensor([5]), peak, t[None], torch.tensor([scale], dtype=torch.float64),
                           segmentation, nocs, depth, K)  # fmt: skip
    assert not other.valid.any()
