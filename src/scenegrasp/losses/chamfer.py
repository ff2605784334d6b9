"""Bidirectional Chamfer distance and nearest neighbours between batched point clouds.

Convention (the one the stage-1 gate ``theta_chamfer = 0.0028`` and the floor of about 0.003 are
quoted in; REFERENCE section 4)::

    chamfer(X, Y) = mean_{x in X} min_{y in Y} |x - y|^2  +  mean_{y in Y} min_{x in X} |x - y|^2

i.e. SQUARED distances, each direction averaged over its own points, the two directions SUMMED
(pytorch3d's ``chamfer_distance`` with its default point reduction). In canonical units (unit
bounding-box diagonal) it is scale free.

How it is computed: the (B, N, M) matrix of squared distances is formed WITHOUT autograd (in batch
chunks, so its memory stays bounded) only to find the nearest neighbours; the distances of the
matched pairs are then recomputed as ``|x - y[idx]|^2`` with autograd. The gradient of a minimum
is the gradient at its arg-min, so this is exact, it keeps no (B, N, M) tensor alive for the
backward pass, and matched pairs of identical points give exactly 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

# Squared-distance matrices are built in batch chunks of at most this many elements (1 GiB fp32).
_MAX_PAIRWISE_ELEMENTS = 1 << 28


def _check_clouds(x: Tensor, y: Tensor, names: tuple[str, str] = ("x", "y")) -> None:
    for t, name in zip((x, y), names):
        if t.ndim != 3 or t.shape[-1] != 3:
            raise ValueError(f"{name} must have shape (B, N, 3), got {tuple(t.shape)}")
        if t.shape[1] == 0:
            raise ValueError(f"{name} has no points")
    if x.shape[0] != y.shape[0]:
        raise ValueError(
            f"{names[0]} and {names[1]} must have the same batch size, got {x.shape[0]} and {y.shape[0]}"
        )


def gather_points(values: Tensor, idx: Tensor) -> Tensor:
    """Per-sample gather along the point axis.

    Args:
        values: (B, M) or (B, M, C); idx: (B, N) int64 indices into M.
    Returns:
        (B, N) or (B, N, C): ``values[b, idx[b, n]]``.
    """
    if values.ndim == 2:
        return values.gather(1, idx)
    return values.gather(1, idx.unsqueeze(-1).expand(-1, -1, values.shape[-1]))


@torch.no_grad()
def _nearest_indices(x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    """Arg-min indices both ways: (B, N) into y and (B, M) into x.

    Half precision (autocast or fp16/bf16 inputs) is not accurate enough to rank neighbours a few
    millimetres apart, so the search always runs in at least float32.
    """
    if x.dtype in (torch.float16, torch.bfloat16):
        x, y = x.float(), y.float()
    with torch.autocast(device_type=x.device.type, enabled=False):
        return _nearest_indices_fp32(x, y)


def _nearest_indices_fp32(x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    b, n, _ = x.shape
    m = y.shape[1]
    chunk = max(1, _MAX_PAIRWISE_ELEMENTS // max(1, n * m))
    idx_xy, idx_yx = [], []
    for s in range(0, b, chunk):
        xs, ys = x[s : s + chunk], y[s : s + chunk]
        # |x|^2 + |y|^2 - 2 x.y: one batched matmul; only the arg-min is used, so the cancellation
        # error of this form (~1e-7 relative) can at worst swap two near-equidistant neighbours.
        d2 = torch.baddbmm(
            (xs * xs).sum(-1, keepdim=True) + (ys * ys).sum(-1).unsqueeze(1),
            xs,
            ys.transpose(1, 2),
            alpha=-2.0,
        )
        idx_xy.append(d2.argmin(dim=2))
        idx_yx.append(d2.argmin(dim=1))
    return torch.cat(idx_xy), torch.cat(idx_yx)


def _pair_dist2(x: Tensor, y: Tensor, idx: Tensor) -> Tensor:
    return (x - gather_points(y, idx)).square().sum(-1)


@dataclass(frozen=True)
class ChamferTerms:
    """Both directions of the nearest-neighbour search between x (B, N, 3) and y (B, M, 3).

    Attributes:
        dist2_xy: (B, N) squared distance from each x to its nearest y (differentiable).
        idx_xy: (B, N) int64 index of that y.
        dist2_yx: (B, M) squared distance from each y to its nearest x (differentiable).
        idx_yx: (B, M) int64 index of that x.
    """

    dist2_xy: Tensor
    idx_xy: Tensor
    dist2_yx: Tensor
    idx_yx: Tensor

    @property
    def chamfer(self) -> Tensor:
        """(B,) mean squared distance x -> y plus mean squared distance y -> x."""
        return self.dist2_xy.mean(dim=1) + self.dist2_yx.mean(dim=1)


def chamfer_terms(x: Tensor, y: Tensor) -> ChamferTerms:
    """Nearest neighbours and squared distances both ways (see :class:`ChamferTerms`).

    Args:
        x: (B, N, 3); y: (B, M, 3), same dtype and device.
    """
    _check_clouds(x, y)
    idx_xy, idx_yx = _nearest_indices(x.detach(), y.detach())
    return ChamferTerms(_pair_dist2(x, y, idx_xy), idx_xy, _pair_dist2(y, x, idx_yx), idx_yx)


def nearest_neighbours(x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
    """For every point of x its nearest point of y.

    Args:
        x: (B, N, 3); y: (B, M, 3).
    Returns:
        dist2 (B, N) squared distances (differentiable w.r.t. x and y), idx (B, N) int64 into y.
    """
    _check_clouds(x, y)
    # Only one direction is needed; the shared helper computes both from one matrix, which costs
    # one extra arg-min over a matrix that exists anyway.
    idx, _ = _nearest_indices(x.detach(), y.detach())
    return _pair_dist2(x, y, idx), idx


def radius_nearest_neighbours(x: Tensor, y: Tensor, radius: float) -> tuple[Tensor, Tensor]:
    """The paper's ``nn_theta(X, Y)``: each x paired with its nearest y if closer than ``radius``.

    Args:
        x: (B, N, 3); y: (B, M, 3); radius: Euclidean distance (strict ``<``, as in the paper).
    Returns:
        idx (B, N) int64 into y (the nearest y, whether or not it is close enough) and
        valid (B, N) bool: the pair is within ``radius``.
    """
    dist2, idx = nearest_neighbours(x.detach(), y.detach())
    return idx, dist2 < radius**2


def chamfer_distance(x: Tensor, y: Tensor, reduction: Literal["none", "mean"] = "none") -> Tensor:
    """Bidirectional squared-distance Chamfer distance (module docstring).

    Args:
        x: (B, N, 3); y: (B, M, 3).
        reduction: ``"none"`` -> (B,) per sample; ``"mean"`` -> scalar mean over the batch.
    """
    if reduction not in ("none", "mean"):
        raise ValueError(f"reduction must be 'none' or 'mean', got {reduction!r}")
    per_sample = chamfer_terms(x, y).chamfer
    return per_sample if reduction == "none" else per_sample.mean()
