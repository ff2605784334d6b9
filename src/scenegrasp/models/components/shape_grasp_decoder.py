"""Decoder of the stage-1 shape-grasp auto-encoder: (embedding, scale) -> shape and dense grasps.

Fully connected layers ``(E + 1) -> 512 -> 1024 -> N * (10 + n_bins)`` (ReLU after the hidden
layers, none on the output), reshaped to ``(B, N, 10 + n_bins)`` and split per point into
(paper section III-A, REFERENCE section 4)::

    channel   0:3    xyz in the canonical frame (no activation)
              3      grasp-success logit (sigmoid -> gs)
              4:7    z1 -> baseline  b = z1 / |z1|
              7:10   z2 -> approach  a = normalize(z2 - <b, z2> b)   (Gram-Schmidt)
              10:    width-bin logits (softmax over the bins)

Two departures from the public code and the paper, both fixes:

* The paper writes ``a = (z2 - <b, z2> b) / |z2|``, which is not a unit vector unless ``z2`` is
  already perpendicular to ``b``; we divide by the norm of the projected vector.
* The public code takes the width softmax over dim 0, the batch, which collapses the widths when
  one object is decoded (every bin probability is 1); we take it over the last, bin, axis.

The decoder is what the scene network of stage 2 reuses: it decodes the K objects of a frame in
one batch, and a decoded object does not depend on the others in the batch.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional as F

#: Channels of one decoded point before the width bins (xyz 3, gs 1, z1 3, z2 3).
N_GEOMETRY_CHANNELS = 10
SCALE_INPUTS = ("metres", "normalised")


def gram_schmidt(z1: Tensor, z2: Tensor, eps: float = 1e-8) -> tuple[Tensor, Tensor]:
    """Two unit, perpendicular directions from two raw 3-vectors.

    Args:
        z1: (..., 3) raw baseline direction.
        z2: (..., 3) raw approach direction.
        eps: lower bound of the norms divided by (a zero or parallel input gives a zero vector,
            not NaN).

    Returns:
        ``(b, a)``, each (..., 3): ``b = z1 / |z1|`` and ``a = normalize(z2 - <b, z2> b)``.
    """
    b, residual = _orthogonalise(z1, z2, eps)
    return b, F.normalize(residual, dim=-1, eps=eps)


def _orthogonalise(z1: Tensor, z2: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    """``b = z1 / |z1|`` and the part of ``z2`` perpendicular to it, each (..., 3)."""
    b = F.normalize(z1, dim=-1, eps=eps)
    return b, z2 - (b * z2).sum(dim=-1, keepdim=True) * b


def gram_schmidt_norms(z1: Tensor, z2: Tensor) -> tuple[Tensor, Tensor]:
    """The norms :func:`gram_schmidt` divides by: ``|z1|`` and ``|z2 - <b, z2> b|``, each (...,).

    They are the conditioning of the two unit directions: an error ``d`` in the raw vectors
    moves ``b`` by about ``d / |z1|`` and ``a`` by about ``d / |z2 - <b, z2> b|``.
    """
    _, residual = _orthogonalise(z1, z2, eps=1e-8)  # the eps gram_schmidt uses
    return z1.norm(dim=-1), residual.norm(dim=-1)


@dataclass
class ShapeGraspOutput:
    """What the decoder predicts for B objects of N points each (canonical frame).

    Attributes:
        points: (B, N, 3) surface points, canonical frame (unit bounding-box diagonal).
        grasp_logit: (B, N) grasp-success logits (:attr:`grasp_prob` is their sigmoid).
        width_logits: (B, N, n_bins) logits of the width bins, equal bins over [0, max_width].
        baseline: (B, N, 3) unit closing direction b.
        approach: (B, N, 3) unit approach direction a, perpendicular to b.
        max_width: the gripper's maximum opening (m): the bins span [0, max_width].
        embedding: (B, E) the embedding that was decoded, when :meth:`ShapeGraspAE.forward`
            made it; ``None`` after a plain decode.
    """

    points: Tensor
    grasp_logit: Tensor
    width_logits: Tensor
    baseline: Tensor
    approach: Tensor
    max_width: float = 0.08
    embedding: Tensor | None = None

    @property
    def n_width_bins(self) -> int:
        return int(self.width_logits.shape[-1])

    @property
    def bin_size(self) -> float:
        """Width of one bin (m)."""
        return self.max_width / self.n_width_bins

    @property
    def grasp_prob(self) -> Tensor:
        """(B, N) grasp-success probability gs in [0, 1]."""
        return torch.sigmoid(self.grasp_logit)

    @property
    def width_prob(self) -> Tensor:
        """(B, N, n_bins) probability of each width bin: softmax over the LAST (bin) axis.

        The public SceneGrasp code takes this softmax over dim 0, the batch: with one decoded
        object every probability is then 1, and in a batch the bins of a point compete with the
        same point of the other objects. That is a bug; this is the softmax over the bins.
        """
        return torch.softmax(self.width_logits, dim=-1)

    @property
    def width_bin(self) -> Tensor:
        """(B, N) int64 index of the most likely width bin."""
        return self.width_logits.argmax(dim=-1)

    @property
    def width(self) -> Tensor:
        """(B, N) decoded width (m): the centre of the arg-max bin (REFERENCE section 3)."""
        return (self.width_bin.to(self.points.dtype) + 0.5) * self.bin_size

    def _map(self, fn: Callable[[Tensor], Tensor]) -> ShapeGraspOutput:
        changes: dict[str, Any] = {
            f.name: fn(getattr(self, f.name))
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), Tensor)
        }
        return dataclasses.replace(self, **changes)

    def detach(self) -> ShapeGraspOutput:
        """A copy whose tensors are detached from the autograd graph."""
        return self._map(Tensor.detach)

    def to(self, *args, **kwargs) -> ShapeGraspOutput:
        """A copy with every tensor moved/cast by ``Tensor.to(*args, **kwargs)``."""
        return self._map(lambda t: t.to(*args, **kwargs))

    def __len__(self) -> int:
        return int(self.points.shape[0])


def check_embedding_and_scale(
    embedding: Tensor, scale: Tensor, embedding_dim: int, values: bool = True
) -> None:
    """Raise ``ValueError`` unless ``embedding`` is floating (B, E) and ``scale`` is (B,).

    ``values=True`` also refuses a non-finite embedding and a scale that is not a positive
    finite number (this reads the tensors: a device sync on a GPU).
    """
    if not isinstance(embedding, Tensor):
        raise ValueError(f"embedding must be a torch.Tensor, got {type(embedding).__name__}")
    if not isinstance(scale, Tensor):
        raise ValueError(f"scale must be a torch.Tensor, got {type(scale).__name__}")
    if embedding.ndim != 2 or embedding.shape[1] != embedding_dim or embedding.shape[0] < 1:
        raise ValueError(
            f"embedding must have shape (B, {embedding_dim}) with B >= 1, "
            f"got {tuple(embedding.shape)}"
        )
    if not embedding.is_floating_point():
        raise ValueError(f"embedding must be a floating-point tensor, got {embedding.dtype}")
    if scale.shape != embedding.shape[:1]:
        raise ValueError(
            f"scale must have shape (B,) = ({embedding.shape[0]},), one metric scale per "
            f"embedding, got {tuple(scale.shape)}"
        )
    if scale.dtype == torch.bool or scale.is_complex():
        raise ValueError(f"scale must be a real tensor, got {scale.dtype}")
    if values:
        if not bool(torch.isfinite(embedding).all()):
            raise ValueError("embedding contains NaN or inf")
        ok = torch.isfinite(scale) & (scale > 0)
        if not bool(ok.all()):
            bad = scale[~ok][:5].tolist()
            raise ValueError(f"scale must be positive finite metres, got {bad}")


class GraspDecoderBase(nn.Module):
    """What every decoder family shares: checked sizes, the scale input and the split of the
    raw (B, N, channels) output (layout in the module docstring) into a
    :class:`ShapeGraspOutput`. Subclasses define ``raw``."""

    def __init__(
        self,
        embedding_dim: int,
        n_points: int,
        n_width_bins: int,
        max_width: float,
        use_scale: bool,
        scale_input: str,
        scale_reference: float,
        check_values: bool,
        hidden: Sequence[int],
    ) -> None:
        super().__init__()
        if min(embedding_dim, n_points, n_width_bins, *hidden) < 1:
            raise ValueError("embedding_dim, n_points, n_width_bins and widths must be positive")
        if scale_input not in SCALE_INPUTS:
            raise ValueError(f"scale_input must be one of {SCALE_INPUTS}, got {scale_input!r}")
        if not max_width > 0 or not scale_reference > 0:
            raise ValueError("max_width and scale_reference must be positive")
        self.embedding_dim = embedding_dim
        self.n_points = n_points
        self.n_width_bins = n_width_bins
        self.max_width = float(max_width)
        self.use_scale = use_scale
        self.scale_input = scale_input
        self.scale_reference = float(scale_reference)
        self.check_values = check_values
        self.channels = N_GEOMETRY_CHANNELS + n_width_bins

    def scale_feature(self, scale: Tensor) -> Tensor:
        """(B,) metres -> (B, 1) the decoder's scale input (see ``scale_input``)."""
        if self.scale_input == "normalised":
            scale = scale / self.scale_reference
        return scale.unsqueeze(-1)

    def split_raw(self, raw: Tensor) -> ShapeGraspOutput:
        """(B, N, channels) raw outputs -> :class:`ShapeGraspOutput` (Gram-Schmidt applied)."""
        baseline, approach = gram_schmidt(raw[..., 4:7], raw[..., 7:10])
        return ShapeGraspOutput(
            points=raw[..., 0:3],
            grasp_logit=raw[..., 3],
            width_logits=raw[..., N_GEOMETRY_CHANNELS:],
            baseline=baseline,
            approach=approach,
            max_width=self.max_width,
        )


class ShapeGraspDecoder(GraspDecoderBase):
    """(embedding (B, E), scale (B,) metres) -> :class:`ShapeGraspOutput` of N points each.

    Args:
        embedding_dim: E.
        n_points: N, points per decoded object.
        widths: hidden widths of the fully connected layers (paper: 512, 1024).
        n_width_bins: width bins over [0, max_width] (paper: 10).
        max_width: the gripper's maximum opening (m).
        use_scale: ``False`` is the ablation without the scale input: the first layer takes the
            embedding alone and the scale is ignored (it is still checked).
        scale_input: how the scale enters the decoder: ``"metres"`` as is (the paper's choice;
            object scales are 0.1-0.6 m, a fine input range) or ``"normalised"``, divided by
            ``scale_reference``.
        scale_reference: the divisor for ``scale_input="normalised"`` (m).
        check_values: also refuse NaN/inf and non-positive scales (a device sync on a GPU;
            shapes are always checked).
    """

    def __init__(
        self,
        embedding_dim: int = 128,
        n_points: int = 2048,
        widths: Sequence[int] = (512, 1024),
        n_width_bins: int = 10,
        max_width: float = 0.08,
        use_scale: bool = True,
        scale_input: str = "metres",
        scale_reference: float = 0.3,
        check_values: bool = True,
    ) -> None:
        widths = tuple(widths)
        super().__init__(embedding_dim, n_points, n_width_bins, max_width, use_scale,
                         scale_input, scale_reference, check_values, hidden=widths)  # fmt: skip
        dims = (embedding_dim + int(use_scale), *widths)
        self.hidden = nn.ModuleList(nn.Linear(i, o) for i, o in itertools.pairwise(dims))
        self.out = nn.Linear(dims[-1], n_points * self.channels)

    def forward(self, embedding: Tensor, scale: Tensor) -> ShapeGraspOutput:
        return self.split_raw(self.raw(embedding, scale))

    def raw(self, embedding: Tensor, scale: Tensor) -> Tensor:
        """(B, E) embeddings and (B,) scales (m) -> (B, N, channels) raw outputs, before the
        Gram-Schmidt step (channel layout in the module docstring)."""
        check_embedding_and_scale(embedding, scale, self.embedding_dim, self.check_values)
        x = embedding
        if self.use_scale:
            s = self.scale_feature(scale.to(device=embedding.device, dtype=embedding.dtype))
            x = torch.cat((x, s), dim=-1)
        for layer in self.hidden:
            x = F.relu(layer(x))
        return _weight_major_linear(self.out, x).reshape(embedding.shape[0], self.n_points, -1)


def _weight_major_linear(layer: nn.Linear, x: Tensor) -> Tensor:
    """``layer(x)`` computed as ``W @ x^T``: (B, in) -> (B, out).

    The output layer is (N * 20) x 1024 = 40960 x 1024. For the few rows of a decode batch,
    CPU GEMM kernels run ``x @ W^T`` up to 2-3x slower than ``W @ x^T`` (measured with one
    thread: 10 objects 65 ms against 28 ms; one object 13 ms either way), which would undo the
    point of decoding all objects of a scene in one batch. Same numbers, same parameters.
    """
    return torch.addmm(layer.bias.unsqueeze(1), layer.weight, x.transpose(0, 1)).transpose(0, 1)
