"""The trivial baseline of a grasp-success head: the positive rate per category x scale bin.

A score that knows only the object's category and metric size, fitted on the training labels.
It ranks whole objects (large bottles below small mugs) but not the points of one object, so
its pooled AP is what a head gets for free from the class and the scale, and its per-object
AP is each object's positive rate. A stage-1 model is worth its grasp head only by what it
scores above this prior on the same test items.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor


@dataclass(frozen=True)
class CategoryScalePrior:
    """Positive rate of the grasp labels per (category, scale bin).

    Attributes:
        inner_edges: per NOCS category id, the (n_bins - 1,) inner scale-bin edges (m),
            quantiles of that category's training scales.
        rates: per category id, the (n_bins,) positive rate of each bin (Laplace-smoothed).
        overall: the positive rate over every training label (for a category not seen).
    """

    inner_edges: dict[int, np.ndarray]
    rates: dict[int, np.ndarray]
    overall: float

    @classmethod
    def fit(
        cls, labels: Iterable[tuple[int, float, np.ndarray]], n_bins: int = 4
    ) -> CategoryScalePrior:
        """Fit on ``(category id, scale (m), success (M,) {0, 1})`` for every training item."""
        if n_bins < 1:
            raise ValueError(f"n_bins must be a positive int, got {n_bins}")
        per_cat: dict[int, list[tuple[float, float, int]]] = {}
        pos_total, count_total = 0.0, 0
        for category, scale, success in labels:
            s = np.asarray(success, dtype=np.float64)
            per_cat.setdefault(int(category), []).append((float(scale), float(s.sum()), s.size))
            pos_total += float(s.sum())
            count_total += s.size
        if count_total == 0:
            raise ValueError("no training labels to fit the category x scale prior on")
        edges: dict[int, np.ndarray] = {}
        rates: dict[int, np.ndarray] = {}
        for cid, rows in per_cat.items():
            scales = np.array([r[0] for r in rows])
            inner = np.quantile(scales, np.arange(1, n_bins) / n_bins) if n_bins > 1 else []
            inner = np.unique(np.asarray(inner, dtype=np.float64))
            bins = np.searchsorted(inner, scales, side="right")
            pos = np.bincount(bins, weights=[r[1] for r in rows], minlength=len(inner) + 1)
            cnt = np.bincount(bins, weights=[r[2] for r in rows], minlength=len(inner) + 1)
            edges[cid] = inner
            rates[cid] = (pos + 1.0) / (cnt + 2.0)
        return cls(edges, rates, pos_total / count_total)

    def rate(self, category: Tensor, scale: Tensor) -> Tensor:
        """(B,) category ids and (B,) scales (m) -> (B,) prior positive rates (float32)."""
        cats = category.detach().cpu().long().tolist()
        scales = scale.detach().cpu().double().tolist()
        out = []
        for c, s in zip(cats, scales, strict=True):
            if c not in self.rates:
                out.append(self.overall)
                continue
            out.append(float(self.rates[c][int(np.searchsorted(self.inner_edges[c], s, "right"))]))
        return torch.tensor(out, dtype=torch.float32, device=scale.device)

    def logit(self, category: Tensor, scale: Tensor) -> Tensor:
        """(B,) the prior's rate as a logit (clamped away from 0 and 1)."""
        p = self.rate(category, scale).clamp(1e-6, 1 - 1e-6)
        return torch.log(p) - torch.log1p(-p)

    def to_dict(self) -> dict[str, object]:
        """A JSON-able summary: per category, the bin edges and rates."""
        return {
            "overall": self.overall,
            "categories": {
                str(c): {"inner_edges_m": self.inner_edges[c].tolist(), "rates": r.tolist()}
                for c, r in sorted(self.rates.items())
            },
        }
