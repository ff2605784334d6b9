"""A shape-grasp decoder whose per-point readout is shared: one MLP folds a template into the shape.

The paper's decoder (:class:`~scenegrasp.models.components.shape_grasp_decoder.ShapeGraspDecoder`)
emits ``N x (10 + n_bins)`` numbers from one vector: every output slot learns its own readout,
nothing is shared between points (22 M parameters at N = 1024), and N is fixed by the weights.
Here, as in FoldingNet, a fixed template of N points on the unit sphere (a Fibonacci lattice) is
folded twice by MLPs applied to every point alike, conditioned on the object code
``c = MLP(embedding, scale)``::

    q (N, 3) template  --fold 1-->  p1 = MLP1(q, c)               (B, N, 3) coarse surface
    p1, h1           --fold 2-->  f  = MLP2(p1, h1, c, scale)      (B, N, H) point features
    heads:  xyz = p1 + dxyz(f),  grasp logit = g(f) + offset(c),  z1, z2, width logits (f)

The grasp heads read each point's own feature, which knows where the point is, what object it
is and the metric scale, so "graspable here at this size" is one function for all points. The
per-object ``offset(c)`` (``grasp_offset``) is a logit shared by all the object's points: the
object's base rate, which a per-point readout would otherwise have to learn everywhere.

The output layout is the paper decoder's (channels in ``shape_grasp_decoder``), so the loss,
the metrics, stage 2 and the ONNX export take either decoder. N is a run-time choice:
``decoder(embedding, scale, n_points=256)`` decodes fewer points without retraining.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from scenegrasp.models.components.shape_grasp_decoder import (
    GraspDecoderBase,
    ShapeGraspOutput,
    check_embedding_and_scale,
)


def fibonacci_sphere(n: int, dtype: torch.dtype = torch.float32) -> Tensor:
    """(n, 3) nearly uniform points on the unit sphere (the Fibonacci lattice), deterministic."""
    if n < 1:
        raise ValueError(f"n must be a positive int, got {n}")
    i = torch.arange(n, dtype=torch.float64) + 0.5
    y = 1.0 - 2.0 * i / n
    r = torch.sqrt((1.0 - y * y).clamp(min=0.0))
    phi = i * (math.pi * (3.0 - math.sqrt(5.0)))
    return torch.stack((r * torch.cos(phi), y, r * torch.sin(phi)), dim=-1).to(dtype)


class _PointLayer(nn.Module):
    """A per-point linear layer plus a per-object bias: ``W_p x_point + W_c c_object + b``.

    The object term is computed once per object, not once per point.
    """

    def __init__(self, point_dim: int, object_dim: int, out_dim: int) -> None:
        super().__init__()
        self.point = nn.Linear(point_dim, out_dim)
        self.object = nn.Linear(object_dim, out_dim, bias=False)

    def forward(self, x: Tensor, c: Tensor) -> Tensor:
        """(B or 1, N, point_dim), (B, object_dim) -> (B, N, out_dim)."""
        return self.point(x) + self.object(c).unsqueeze(1)


class PointwiseShapeGraspDecoder(GraspDecoderBase):
    """(embedding (B, E), scale (B,) metres) -> :class:`ShapeGraspOutput` of N points each.

    Args:
        embedding_dim: E.
        n_points: default N decoded per object (any other N can be asked for per call).
        width: H, the hidden width of the shared per-point MLPs and of the object code.
        n_width_bins: width bins over [0, max_width].
        max_width: the gripper's maximum opening (m).
        use_scale: ``False``: the no-scale ablation (the scale is checked, then ignored).
        scale_input: ``"metres"`` or ``"normalised"`` (divided by ``scale_reference``).
        scale_reference: the divisor of ``scale_input="normalised"`` (m).
        grasp_offset: add a per-object grasp logit predicted from the object code.
        check_values: also refuse NaN/inf and non-positive scales (a device sync on a GPU).
    """

    def __init__(
        self,
        embedding_dim: int = 128,
        n_points: int = 2048,
        width: int = 128,
        n_width_bins: int = 10,
        max_width: float = 0.08,
        use_scale: bool = True,
        scale_input: str = "metres",
        scale_reference: float = 0.3,
        grasp_offset: bool = True,
        check_values: bool = True,
    ) -> None:
        super().__init__(embedding_dim, n_points, n_width_bins, max_width, use_scale,
                         scale_input, scale_reference, check_values, hidden=(width,))  # fmt: skip
        h = width
        self.code = nn.Sequential(
            nn.Linear(embedding_dim + int(use_scale), h), nn.ReLU(), nn.Linear(h, h), nn.ReLU()
        )
        self.fold1_in = _PointLayer(3, h, h)
        self.fold1 = nn.Sequential(nn.ReLU(), nn.Linear(h, h), nn.ReLU())
        self.fold1_out = nn.Linear(h, 3)
        # fold 2 sees the coarse point, fold 1's feature there and the scale again
        self.fold2_in = _PointLayer(3 + h + int(use_scale), h, h)
        self.fold2 = nn.Sequential(
            nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU()
        )
        self.head = nn.Linear(h, self.channels)
        self.offset = nn.Linear(h, 1) if grasp_offset else None
        self.register_buffer("template", fibonacci_sphere(n_points), persistent=False)

    def _template(self, n_points: int, like: Tensor) -> Tensor:
        template = self.get_buffer("template")
        if n_points == template.shape[0]:
            return template.to(dtype=like.dtype)
        return fibonacci_sphere(n_points, like.dtype).to(like.device)

    def forward(
        self, embedding: Tensor, scale: Tensor, n_points: int | None = None
    ) -> ShapeGraspOutput:
        return self.split_raw(self.raw(embedding, scale, n_points))

    def raw(self, embedding: Tensor, scale: Tensor, n_points: int | None = None) -> Tensor:
        """(B, E) embeddings and (B,) scales (m) -> (B, N, channels) raw outputs, before the
        Gram-Schmidt step (the paper decoder's channel layout)."""
        check_embedding_and_scale(embedding, scale, self.embedding_dim, self.check_values)
        n = self.n_points if n_points is None else int(n_points)
        b = embedding.shape[0]
        x = embedding
        s = None
        if self.use_scale:
            s = self.scale_feature(scale.to(device=embedding.device, dtype=embedding.dtype))
            x = torch.cat((x, s), dim=-1)
        c = self.code(x)  # (B, H)
        q = self._template(n, embedding).unsqueeze(0)  # (1, N, 3)
        h1 = self.fold1(self.fold1_in(q, c))  # (B, N, H)
        p1 = self.fold1_out(h1)  # (B, N, 3)
        parts = [p1, h1]
        if s is not None:
            parts.append(s.unsqueeze(1).expand(b, n, 1))
        f = self.fold2(self.fold2_in(torch.cat(parts, dim=-1), c))
        out = self.head(f)  # (B, N, channels)
        xyz = p1 + out[..., 0:3]
        logit = out[..., 3:4]
        if self.offset is not None:
            logit = logit + self.offset(c).unsqueeze(1)
        return torch.cat((xyz, logit, out[..., 4:]), dim=-1)


def count_parameters(module: nn.Module) -> int:
    """Trainable parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


__all__ = ["PointwiseShapeGraspDecoder", "count_parameters", "fibonacci_sphere"]
