"""Stage 1: the scale-based shape-grasp auto-encoder (paper section III-A, REFERENCE section 4).

:class:`ShapeGraspAE` = :class:`~scenegrasp.models.components.pointnet.PointNetEncoder` (canonical
point cloud -> 128-d embedding) + :class:`~scenegrasp.models.components.shape_grasp_decoder.
ShapeGraspDecoder` ((embedding, metric scale) -> N canonical points with dense grasps).

The scene network of stage 2 regresses the embedding and reuses :meth:`ShapeGraspAE.decode` to
decode all K objects of a frame in one batch::

    ae = ShapeGraspAE()
    out = ae.decode(embedding, scale)         # (K, 128), (K,) metres -> ShapeGraspOutput
    out.points, out.grasp_prob, out.width     # (K, N, 3), (K, N), (K, N) metres

With ``grasp_prior="category_scale"`` the network adds the category x scale prior of the training
labels (:class:`~scenegrasp.models.components.grasp_prior_table.CategoryScalePriorTable`, buffers
in the state dict, filled by :meth:`ShapeGraspAE.set_grasp_prior`; the training module does it
when fitting starts) to every point's grasp logit, and ``decode`` / ``forward`` need the objects'
NOCS class ids::

    out = ae.decode(embedding, scale, category=category)   # category: (K,) int64, 0..6

Inputs are checked (``ValueError`` naming the tensor) for shape, NaN/inf and non-positive
scales; ``check_inputs=False`` keeps only the shape checks, which never read a tensor's values
(the value checks are a device sync on a GPU). The model is device and dtype agnostic: move it
with ``.to(...)``; the scale is cast to the embedding's device and dtype.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from scenegrasp.metrics.grasp_prior import CategoryScalePrior
from scenegrasp.models.components.grasp_prior_table import (
    GRASP_PRIORS,
    N_PRIOR_CATEGORIES,
    CategoryScalePriorTable,
)
from scenegrasp.models.components.pointnet import PointNetEncoder, check_points
from scenegrasp.models.components.pointwise_decoder import PointwiseShapeGraspDecoder
from scenegrasp.models.components.shape_grasp_decoder import (
    SCALE_INPUTS,
    ShapeGraspDecoder,
    ShapeGraspOutput,
    gram_schmidt,
)

__all__ = [
    "DECODERS",
    "GRASP_PRIORS",
    "ShapeGraspAE",
    "ShapeGraspAEConfig",
    "ShapeGraspOutput",
    "gram_schmidt",
]

#: ``mlp``: the paper's fully connected decoder; ``pointwise``: one MLP shared by all points.
DECODERS = ("mlp", "pointwise")


@dataclass(frozen=True)
class ShapeGraspAEConfig:
    """Sizes of the auto-encoder; the defaults are the paper's.

    Attributes:
        n_points: N, points per decoded object (the decoder's output size; the encoder takes
            any number).
        embedding_dim: E, the shape-grasp embedding.
        encoder_point_widths: per-point convolutions before the first global max-pool.
        encoder_global_widths: per-point convolutions after concatenating that global feature.
        decoder: ``"mlp"`` (the paper's: fully connected, N fixed by the weights) or
            ``"pointwise"`` (a template folded by MLPs shared by all points, any N at run
            time; ``components/pointwise_decoder.py``).
        decoder_widths: hidden fully connected layers of the ``mlp`` decoder.
        pointwise_width: hidden width of the ``pointwise`` decoder.
        grasp_offset: the ``pointwise`` decoder adds a per-object grasp logit, shared by all
            of the object's points, predicted from the embedding and the scale.
        grasp_prior: ``"none"`` or ``"category_scale"``: add the category x scale prior logit
            of the training labels to every grasp logit (either decoder; the network learns the
            residual). ``decode`` / ``forward`` then need ``category``.
        grasp_prior_bins: scale bins per category of that prior.
        n_width_bins: equal width bins over [0, max_width].
        max_width: the gripper's maximum opening (m), Panda 0.08.
        use_scale: ``False`` is the ablation whose decoder sees the embedding alone.
        scale_input: ``"metres"``: the metric scale (bounding-box diagonal, m) enters the decoder
            as is, as in the paper; ``"normalised"``: divided by ``scale_reference``.
        scale_reference: divisor of ``scale_input="normalised"`` (m).
        check_inputs: refuse NaN/inf inputs and non-positive scales (shapes are always checked).

    Lists (as Hydra gives them) are accepted for the width tuples.
    """

    n_points: int = 2048
    embedding_dim: int = 128
    encoder_point_widths: tuple[int, ...] = (64, 128)
    encoder_global_widths: tuple[int, ...] = (256, 1024)
    decoder: str = "mlp"
    decoder_widths: tuple[int, ...] = (512, 1024)
    pointwise_width: int = 128
    grasp_offset: bool = True
    grasp_prior: str = "none"
    grasp_prior_bins: int = 4
    n_width_bins: int = 10
    max_width: float = 0.08
    use_scale: bool = True
    scale_input: str = "metres"
    scale_reference: float = 0.3
    check_inputs: bool = True

    def __post_init__(self) -> None:
        for name in ("encoder_point_widths", "encoder_global_widths", "decoder_widths"):
            value = tuple(int(v) for v in getattr(self, name))
            if not value or min(value) < 1:
                raise ValueError(f"{name} must be a non-empty list of positive ints, got {value}")
            object.__setattr__(self, name, value)
        if self.decoder not in DECODERS:
            raise ValueError(f"decoder must be one of {DECODERS}, got {self.decoder!r}")
        if self.grasp_prior not in GRASP_PRIORS:
            raise ValueError(f"grasp_prior must be one of {GRASP_PRIORS}, got {self.grasp_prior!r}")
        for name in ("n_points", "embedding_dim", "n_width_bins", "pointwise_width",
                     "grasp_prior_bins"):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not float(self.max_width) > 0:
            raise ValueError(f"max_width must be positive metres, got {self.max_width!r}")
        if self.scale_input not in SCALE_INPUTS:
            raise ValueError(f"scale_input must be one of {SCALE_INPUTS}, got {self.scale_input!r}")
        if not float(self.scale_reference) > 0:
            raise ValueError(f"scale_reference must be positive, got {self.scale_reference!r}")


class ShapeGraspAE(nn.Module):
    """PointNet encoder + shape-grasp decoder; see the module docstring."""

    def __init__(self, config: ShapeGraspAEConfig | None = None) -> None:
        super().__init__()
        config = config if config is not None else ShapeGraspAEConfig()
        self.config = config
        self.encoder = PointNetEncoder(
            point_widths=config.encoder_point_widths,
            global_widths=config.encoder_global_widths,
            embedding_dim=config.embedding_dim,
            check_values=config.check_inputs,
        )
        common: dict[str, Any] = {
            "embedding_dim": config.embedding_dim,
            "n_points": config.n_points,
            "n_width_bins": config.n_width_bins,
            "max_width": config.max_width,
            "use_scale": config.use_scale,
            "scale_input": config.scale_input,
            "scale_reference": config.scale_reference,
            "check_values": config.check_inputs,
        }
        self.decoder: ShapeGraspDecoder | PointwiseShapeGraspDecoder
        if config.decoder == "pointwise":
            self.decoder = PointwiseShapeGraspDecoder(
                width=config.pointwise_width, grasp_offset=config.grasp_offset, **common
            )
        else:
            self.decoder = ShapeGraspDecoder(widths=config.decoder_widths, **common)
        #: the category x scale prior table (``grasp_prior="category_scale"``), else None
        self.prior_table: CategoryScalePriorTable | None = None
        if config.grasp_prior == "category_scale":
            self.prior_table = CategoryScalePriorTable(config.grasp_prior_bins)

    def set_grasp_prior(self, prior: CategoryScalePrior) -> None:
        """Fill the prior table from a :class:`CategoryScalePrior` fitted on the training labels
        with ``n_bins = config.grasp_prior_bins``."""
        if self.prior_table is None:
            raise ValueError(
                "this model has no grasp prior (model_config.grasp_prior=none); build it with "
                "grasp_prior=category_scale"
            )
        self.prior_table.load_prior(prior)

    def encode(self, points: Tensor) -> Tensor:
        """(B, N_in, 3) canonical points, any N_in >= 1 -> (B, E) embedding."""
        return self.encoder(points)

    def decode(
        self, embedding: Tensor, scale: Tensor, category: Tensor | None = None
    ) -> ShapeGraspOutput:
        """(B, E) embeddings and (B,) metric scales (m) -> B decoded objects of N points.

        ``category``: (B,) int64 NOCS class ids (0 = distractor, 1-6), required when the model
        has a grasp prior (``config.grasp_prior="category_scale"``), whose logit is then added to
        every point's grasp logit; checked and ignored without one.

        Objects are decoded independently: a batch of K gives the same as K single decodes.
        """
        self._check_category(category, scale)
        out = self.decoder(embedding, scale)
        if self.prior_table is not None:
            assert category is not None  # _check_category
            prior = self.prior_table(category, scale).to(out.grasp_logit)
            out.grasp_logit = out.grasp_logit + prior.unsqueeze(-1)
        return out

    def _check_category(self, category: Tensor | None, scale: Tensor) -> None:
        if category is None:
            if self.prior_table is not None:
                raise ValueError(
                    "this model adds the category x scale grasp prior "
                    "(model_config.grasp_prior=category_scale): pass category=(B,) int64 NOCS "
                    "class ids to decode/forward"
                )
            return
        if not isinstance(category, Tensor):
            raise ValueError(f"category must be a torch.Tensor, got {type(category).__name__}")
        if isinstance(scale, Tensor) and category.shape != scale.shape:
            raise ValueError(
                f"category must have shape (B,) = {tuple(scale.shape)}, one NOCS class id per "
                f"object, got {tuple(category.shape)}"
            )
        if category.dtype not in (torch.int64, torch.int32):
            raise ValueError(f"category must be an int64 tensor of NOCS ids, got {category.dtype}")
        if self.prior_table is not None and self.config.check_inputs:
            if not self.prior_table.is_fitted():
                raise ValueError(
                    "the grasp prior table is not fitted: call model.set_grasp_prior("
                    "CategoryScalePrior.fit(train_labels, n_bins)) or load a trained checkpoint"
                )
            ok = (category >= 0) & (category < N_PRIOR_CATEGORIES)
            if not bool(ok.all()):
                bad = category[~ok][:5].tolist()
                raise ValueError(
                    f"category must hold NOCS ids 0..{N_PRIOR_CATEGORIES - 1}, got {bad}"
                )

    def forward(
        self, points: Tensor, scale: Tensor, category: Tensor | None = None
    ) -> ShapeGraspOutput:
        """Encode (B, N_in, 3) canonical points and decode them at (B,) metric scales.

        ``category``: (B,) int64 NOCS ids, as in :meth:`decode`. The returned output also holds
        the ``embedding`` (B, E).
        """
        check_points(points, "points", values=False)
        if not isinstance(scale, Tensor) or scale.shape != points.shape[:1]:
            got = tuple(scale.shape) if isinstance(scale, Tensor) else type(scale).__name__
            raise ValueError(
                f"scale must have shape (B,) = ({points.shape[0]},), one metric scale per point "
                f"cloud, got {got}"
            )
        self._check_category(category, scale)  # before the encoder's work
        embedding = self.encode(points)
        out = self.decode(embedding, scale, category)
        out.embedding = embedding
        return out
