"""The category x scale prior as a lookup table inside the stage-1 network (issue 14, item 1).

:class:`~scenegrasp.metrics.grasp_prior.CategoryScalePrior` (the positive rate of the training
labels per NOCS category and scale bin) is copied into fixed-size buffers, so that it travels in
the state dict (checkpoints carry it) and moves with ``.to(...)``. With
``ShapeGraspAEConfig.grasp_prior="category_scale"`` the auto-encoder adds the table's logit,
``logit(rate(category, scale))``, to every point's grasp-success logit: the network then learns
the residual on top of the object's base rate.

Layout, for C = 7 NOCS ids (0 = distractor, 1-6 the categories) and B scale bins::

    inner_edges  (C, B - 1)  float32  ascending inner bin edges (m); unused slots +inf
    logits       (C, B)      float32  the prior logit of each bin
    fitted       ()          bool     False until :meth:`CategoryScalePriorTable.load_prior`

A category the prior was not fitted on gets the overall training rate in every bin. The bin of a
scale is ``sum(scale >= inner_edges)`` (the prior's ``searchsorted(..., side="right")``), written
with comparisons only so that the table exports to ONNX.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor, nn

from scenegrasp.metrics.grasp_prior import CategoryScalePrior
from scenegrasp.objects.categories import ID_TO_CATEGORY

__all__ = ["GRASP_PRIORS", "N_PRIOR_CATEGORIES", "CategoryScalePriorTable"]

#: ``none``: no prior in the network; ``category_scale``: the table's logit is added.
GRASP_PRIORS = ("none", "category_scale")
#: rows of the table: NOCS ids 0 (distractor) to 6
N_PRIOR_CATEGORIES = max(ID_TO_CATEGORY) + 1
_EPS = 1e-6  # the clamp of CategoryScalePrior.logit


def _logit(p: np.ndarray | float) -> np.ndarray:
    q = np.clip(np.asarray(p, dtype=np.float64), _EPS, 1 - _EPS)
    return np.log(q) - np.log1p(-q)


class CategoryScalePriorTable(nn.Module):
    """(K,) NOCS ids and (K,) metric scales (m) -> (K,) prior grasp logits; see the module doc.

    Args:
        n_bins: scale bins per category (the ``n_bins`` the prior is fitted with).
        n_categories: rows, one per NOCS id ``0 .. n_categories - 1``.
    """

    def __init__(self, n_bins: int = 4, n_categories: int = N_PRIOR_CATEGORIES) -> None:
        super().__init__()
        if isinstance(n_bins, bool) or int(n_bins) != n_bins or n_bins < 1:
            raise ValueError(f"n_bins must be a positive int, got {n_bins!r}")
        self.n_bins = int(n_bins)
        self.n_categories = int(n_categories)
        self.register_buffer(
            "inner_edges", torch.full((self.n_categories, self.n_bins - 1), math.inf)
        )
        self.register_buffer("logits", torch.zeros(self.n_categories, self.n_bins))
        self.register_buffer("fitted", torch.tensor(False))

    def load_prior(self, prior: CategoryScalePrior) -> CategoryScalePriorTable:
        """Copy ``prior`` (fitted with at most ``n_bins`` bins) into the buffers, in place."""
        edges = torch.full_like(self.get_buffer("inner_edges"), math.inf, device="cpu")
        logits = torch.full_like(self.get_buffer("logits"), float(_logit(prior.overall)),
                                 device="cpu")  # fmt: skip
        for cid, rates in prior.rates.items():
            if not 0 <= int(cid) < self.n_categories:
                raise ValueError(
                    f"the prior has category id {cid}, outside the table's 0..{self.n_categories - 1}"
                )
            rates = np.asarray(rates, dtype=np.float64)
            inner = np.asarray(prior.inner_edges[cid], dtype=np.float64)
            if len(rates) > self.n_bins or len(inner) != len(rates) - 1:
                raise ValueError(
                    f"category {cid}: the prior has {len(rates)} bins, the table {self.n_bins} "
                    "(fit the prior with n_bins = model_config.grasp_prior_bins)"
                )
            edges[cid, : len(inner)] = torch.from_numpy(inner)
            row = _logit(rates)
            logits[cid, : len(row)] = torch.from_numpy(row)
            logits[cid, len(row) :] = float(row[-1])  # unreachable slots (edges +inf)
        with torch.no_grad():
            self.get_buffer("inner_edges").copy_(edges)
            self.get_buffer("logits").copy_(logits)
            self.get_buffer("fitted").fill_(True)
        return self

    def is_fitted(self) -> bool:
        """Whether :meth:`load_prior` filled the table (here or in a loaded checkpoint)."""
        return bool(self.get_buffer("fitted"))

    def forward(self, category: Tensor, scale: Tensor) -> Tensor:
        """(K,) int64 NOCS ids, (K,) scales (m) -> (K,) prior logits (the table's dtype)."""
        edges = self.get_buffer("inner_edges")[category]  # (K, B - 1)
        s = scale.to(device=edges.device, dtype=edges.dtype).unsqueeze(-1)
        bin_index = (s >= edges).sum(dim=-1, keepdim=True)  # (K, 1)
        return self.get_buffer("logits")[category].gather(1, bin_index).squeeze(1)
