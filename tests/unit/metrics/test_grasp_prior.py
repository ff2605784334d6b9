"""The category x scale prior: fitted rates per bin, lookups, and that it ranks only objects."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scenegrasp.metrics.grasp_prior import CategoryScalePrior


def _labels():
    # category 1: small objects 60 % graspable, large ones 10 %; category 6: 30 % at any size
    rows = []
    for scale in (0.10, 0.12, 0.14, 0.16):
        rows.append((1, scale, np.array([1] * 60 + [0] * 40)))
    for scale in (0.30, 0.32, 0.34, 0.36):
        rows.append((1, scale, np.array([1] * 10 + [0] * 90)))
    for scale in (0.1, 0.2, 0.3, 0.4):
        rows.append((6, scale, np.array([1] * 30 + [0] * 70)))
    return rows


def test_rates_per_bin_and_lookup():
    prior = CategoryScalePrior.fit(_labels(), n_bins=2)
    # two bins per category, split at the median scale; rates Laplace-smoothed
    assert prior.inner_edges[1] == pytest.approx([0.23])
    assert prior.rates[1] == pytest.approx([(240 + 1) / 402, (40 + 1) / 402])
    assert prior.rates[6] == pytest.approx([(60 + 1) / 202, (60 + 1) / 202])
    assert prior.overall == pytest.approx((240 + 40 + 120) / 1200)
    rate = prior.rate(torch.tensor([1, 1, 6, 3]), torch.tensor([0.11, 0.5, 0.2, 0.2]))
    torch.testing.assert_close(
        rate, torch.tensor([241 / 402, 41 / 402, 61 / 202, prior.overall], dtype=torch.float32)
    )
    lg = prior.logit(torch.tensor([1]), torch.tensor([0.11]))
    assert torch.sigmoid(lg).item() == pytest.approx(241 / 402, rel=1e-5)
    assert set(prior.to_dict()["categories"]) == {"1", "6"}


def test_fit_refuses_no_labels_and_bad_bins():
    with pytest.raises(ValueError, match="no training labels"):
        CategoryScalePrior.fit([])
    with pytest.raises(ValueError, match="n_bins"):
        CategoryScalePrior.fit(_labels(), n_bins=0)
