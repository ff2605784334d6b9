"""PointNet encoder of the stage-1 shape-grasp auto-encoder (REFERENCE section 4, paper III-A).

Per-point 1D convolutions ``3 -> 64 -> 128``, the 128-d global max-pool concatenated to every
point (256), per-point convolutions ``256 -> 256 -> 1024``, a global max-pool and a linear layer
``1024 -> embedding``. ReLU after every convolution, none after the linear layer, no BatchNorm.
The layer layout (``Conv1d`` with kernel 1, weights ``(out, in, 1)``) is the one of the public
CenterSnap / SceneGrasp encoder, so its state dict keys and shapes are simple to map.

Max-pooling makes the embedding invariant to the order of the input points and lets the encoder
take any number of points.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.nn import functional as F


def check_points(points: Tensor, name: str = "points", values: bool = True) -> None:
    """Raise ``ValueError`` unless ``points`` is a floating (B, N, 3) tensor, B, N >= 1.

    ``values=True`` also refuses NaN/inf (this reads the tensor: a device sync on a GPU).
    """
    if not isinstance(points, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(points).__name__}")
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (B, N, 3), got {tuple(points.shape)}")
    if points.shape[0] < 1 or points.shape[1] < 1:
        raise ValueError(
            f"{name} must hold at least one cloud of one point, got {tuple(points.shape)}"
        )
    if not points.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {points.dtype}")
    if values and not bool(torch.isfinite(points).all()):
        raise ValueError(f"{name} contains NaN or inf")


class PointNetEncoder(nn.Module):
    """Point cloud (B, N, 3) -> embedding (B, E); any N >= 1, order-invariant.

    Args:
        point_widths: output widths of the per-point convolutions before the first pooling.
        global_widths: output widths of the per-point convolutions after the global feature of
            the first stage (``point_widths[-1]`` wide) is concatenated to every point.
        embedding_dim: E, the output of the final linear layer.
        in_dim: channels of an input point (3: xyz).
        check_values: also refuse NaN/inf inputs in :meth:`forward` (a device sync on a GPU;
            shapes are always checked).
    """

    def __init__(
        self,
        point_widths: Sequence[int] = (64, 128),
        global_widths: Sequence[int] = (256, 1024),
        embedding_dim: int = 128,
        in_dim: int = 3,
        check_values: bool = True,
    ) -> None:
        super().__init__()
        point_widths, global_widths = tuple(point_widths), tuple(global_widths)
        if not point_widths or not global_widths:
            raise ValueError("point_widths and global_widths need at least one layer each")
        if min(*point_widths, *global_widths, embedding_dim, in_dim) < 1:
            raise ValueError("layer widths must be positive")
        self.in_dim = in_dim
        self.embedding_dim = embedding_dim
        self.check_values = check_values
        self.point_convs = nn.ModuleList(
            nn.Conv1d(c_in, c_out, 1) for c_in, c_out in itertools.pairwise((in_dim, *point_widths))
        )
        fused = 2 * point_widths[-1]
        self.global_convs = nn.ModuleList(
            nn.Conv1d(c_in, c_out, 1) for c_in, c_out in itertools.pairwise((fused, *global_widths))
        )
        self.fc = nn.Linear(global_widths[-1], embedding_dim)

    def forward(self, points: Tensor) -> Tensor:
        """(B, N, 3) canonical points -> (B, E) embedding."""
        check_points(points, "points", values=self.check_values)
        x = points.transpose(1, 2)  # (B, 3, N): Conv1d layout
        for conv in self.point_convs:
            x = F.relu(conv(x))
        pooled = x.amax(dim=2, keepdim=True)  # (B, C, 1)
        x = torch.cat((x, pooled.expand_as(x)), dim=1)
        for conv in self.global_convs:
            x = F.relu(conv(x))
        return self.fc(x.amax(dim=2))
