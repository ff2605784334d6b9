"""SceneGrasp-Net, the stage-2 scene network (paper section III-B, REFERENCE section 5).

One RGB-D frame in, dense maps out, in one forward pass::

    net = SceneGraspNet(SceneGraspNetConfig.paper())     # or .fast(), or SceneGraspNet.from_preset
    out = net(rgb, depth)            # (B, 3, H, W) in [0, 1], (B, 1, H, W) metres (0 = no reading)
    out["heatmap"]                   # (B, 1, H, W) object-centre heatmap in [0, 1]
    out["pose"]                      # (B, R + 4, H/8, W/8)

=================  ========================  =================================================
key                shape                     meaning
=================  ========================  =================================================
``heatmap_logits`` (B, 1, H, W)              pre-sigmoid heatmap
``heatmap``        (B, 1, H, W)              ``sigmoid(heatmap_logits)``; REFERENCE 5's MSE
                                             (x100) loss compares THIS with the Gaussian target
``segmentation``   (B, num_classes, H, W)    semantic logits (0 = background, NOCS ids 1..6)
``depth``          (B, 1, H, W)              auxiliary depth, metres (the head predicts
                                             ``depth / depth_scale``; the net multiplies back)
``embedding``      (B, E, H/8, W/8)          shape-grasp embedding (E = 128)
``pose``           (B, R + 4, H/8, W/8)      ``[rotation raw (R = 9 "9d" / 6 "6d") |
                                             translation (3, m) | scale (1, m)]``; decode
                                             vectors read at peaks with
                                             :func:`~scenegrasp.models.scene_net.heads.split_pose`
``cell_class``     (B, num_classes, H/8,     class logits per cell (``class_head="cell"``
                   W/8)                      only): decoding reads the class here instead of
                                             from ``segmentation``
``yaw``            (B, 2K, H/8, W/8)         yaw bin logits (K) and residuals (K)
                                             (``yaw_bins = K > 0`` only)
=================  ========================  =================================================

H and W must be multiples of 32. Inputs are checked (``ValueError`` naming the tensor and the
rule): shapes and dtype always, NaN/inf and value ranges unless ``check_inputs=False`` (those
read the tensors: a device sync on a GPU). The checks are skipped while tracing / exporting.
The model is device-agnostic: the normalisation constants are buffers that move with ``.to()``.

Presets (:meth:`SceneGraspNetConfig.paper`, :meth:`SceneGraspNetConfig.fast`; Hydra
``conf/scene_net/{paper,fast}.yaml``): ``paper`` is the public CenterSnap/SceneGrasp code's
layout (its default ``num_filters_scale=4``, BatchNorm); ``fast`` is our real-time CPU design.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from scenegrasp.encoding.pose_anchor import PoseAnchor, decode_anchor
from scenegrasp.encoding.rotation import rotation_channels, rotation_to_output
from scenegrasp.models.scene_net.backbone import FPN, DepthStem, ResNetTrunk, RGBStem
from scenegrasp.models.scene_net.config import (
    CLASS_HEADS,
    PRESETS,
    SceneGraspNetConfig,
    _net_config,
    preset_config,
)
from scenegrasp.models.scene_net.heads import HeadGroup, pose_channels

__all__ = [
    "CELL_OUTPUTS",
    "CLASS_HEADS",
    "OUTPUT_KEYS",
    "PRESETS",
    "SIZE_DIVISOR",
    "SceneGraspNet",
    "SceneGraspNetConfig",
    "add_embedding_mean",
    "check_scene_inputs",
    "preset_config",
]


#: The keys of :meth:`SceneGraspNet.forward`'s output, in order.
OUTPUT_KEYS: tuple[str, ...] = (
    "heatmap_logits",
    "heatmap",
    "segmentation",
    "depth",
    "embedding",
    "pose",
)


#: H and W must be multiples of this (the trunk's output stride).
SIZE_DIVISOR = 32


#: Stride of ``embedding`` and ``pose``.
CELL_STRIDE = 8


#: The outputs at stride :data:`CELL_STRIDE` (the rest are full resolution).
CELL_OUTPUTS: tuple[str, ...] = ("embedding", "pose", "cell_class", "yaw")


#: The heatmap's initial per-pixel value (the bias of its logit).
HEATMAP_PRIOR = 0.1


#: The scale prior (m) of every class before it is fitted to the training objects.
DEFAULT_SCALE_PRIOR = 0.25


class SceneGraspNet(nn.Module):
    """RGB-D -> dense heatmap, segmentation, depth, embedding and pose maps; see the module doc.

    Args:
        config: :class:`SceneGraspNetConfig` or a mapping of its fields (a DictConfig too);
            ``None``: the paper layout.
    """

    rgb_mean: Tensor
    rgb_std: Tensor
    scale_prior: Tensor
    scale_prior_count: Tensor
    embedding_mean: Tensor
    embedding_mean_count: Tensor
    embedding_class_mean: Tensor

    def __init__(self, config: SceneGraspNetConfig | Mapping[str, Any] | None = None) -> None:
        super().__init__()
        config = _net_config(config)
        self.config = config
        self.rgb_stem = RGBStem(config.rgb_stem_channels)
        self.depth_stem = DepthStem(
            config.depth_stem_channels, config.depth_refine_channels, config.depth_refine_dilation
        )
        self.trunk = ResNetTrunk(
            self.rgb_stem.out_channels + self.depth_stem.out_channels,
            block=config.block,
            blocks_per_stage=config.blocks_per_stage,
            stage_widths=config.stage_widths,
            bottleneck_widths=config.bottleneck_widths,
            stride_in_1x1=config.stride_in_1x1,
            separable=config.separable,
        )
        self.fpn = FPN(
            self.trunk.out_channels,
            config.fpn_channels,
            first_level=2 if config.dense_head_stride == 4 else 3,
            separable=config.separable,
        )
        self.dense_heads = HeadGroup(
            (1, config.num_classes, 1, *((3,) if config.nocs_head else ())),
            in_strides=self.fpn.strides,
            conv_channels=config.dense_head_channels,
            common_stride=config.dense_head_stride,
            upsample=config.dense_head_stride,
            in_channels=config.fpn_channels,
            shared=config.shared_heads,
            separable=config.separable,
        )
        # pose last: _init_anchored_pose finds its channels at the end of the last predictor
        cell_class = (config.num_classes,) if config.class_head == "cell" else ()
        yaw = (2 * config.yaw_bins,) if config.yaw_bins else ()
        self.cell_heads = HeadGroup(
            (config.embedding_dim, *cell_class, *yaw, pose_channels(config.rotation)),
            in_strides=(8, 16, 32),
            conv_channels=config.cell_head_channels,
            common_stride=CELL_STRIDE,
            in_channels=config.fpn_channels,
            shared=config.shared_heads,
            separable=config.separable,
        )
        if self.uses_scale_prior:
            # per class id, the median training scale (m), and how many objects it was fitted
            # on (0: not fitted yet, DEFAULT_SCALE_PRIOR everywhere)
            self.register_buffer(
                "scale_prior", torch.full((config.num_classes,), DEFAULT_SCALE_PRIOR)
            )
            self.register_buffer("scale_prior_count", torch.zeros((), dtype=torch.long))
        # the mean training embedding the embedding channels are residuals from, and how many
        # objects it was fitted on (0: not fitted yet, zeros); see fit_embedding_mean
        self.register_buffer("embedding_mean", torch.zeros(config.embedding_dim))
        self.register_buffer("embedding_mean_count", torch.zeros((), dtype=torch.long))
        if config.embedding_start == "class_mean":  # one row per class id, background's unused
            self.register_buffer(
                "embedding_class_mean", torch.zeros(config.num_classes, config.embedding_dim)
            )
        self.register_buffer("rgb_mean", torch.tensor(config.rgb_mean).view(1, 3, 1, 1))
        self.register_buffer("rgb_std", torch.tensor(config.rgb_std).view(1, 3, 1, 1))
        self._init_weights()

    @property
    def uses_scale_prior(self) -> bool:
        """Whether the scale channel is relative to the ``scale_prior`` buffer."""
        c = self.config
        return c.pose_encoding == "anchored" and c.scale_encoding == "class_prior"

    @property
    def scale_prior_fitted(self) -> bool:
        """Whether ``scale_prior`` holds training medians (see :meth:`fit_scale_prior`)."""
        return self.uses_scale_prior and int(self.scale_prior_count) > 0

    def fit_scale_prior(self, class_id: Tensor, scale: Tensor) -> None:
        """Set ``scale_prior`` to the median ``scale`` (m) of each class id of ``class_id``
        (training instances, (N,)); a class without instances gets the overall median."""
        if not self.uses_scale_prior:
            return
        if len(scale) == 0:
            raise ValueError("no training instances to fit the scale prior on")
        scale = scale.to(self.scale_prior)
        prior = torch.full_like(self.scale_prior, float(scale.median()))
        for c in torch.unique(class_id).tolist():
            if 0 <= c < prior.shape[0]:
                prior[c] = scale[class_id == c].median()
        self.scale_prior.copy_(prior)
        self.scale_prior_count.fill_(len(scale))

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str,
                              *args: Any, **kwargs: Any) -> None:  # fmt: skip
        # as BatchNorm does for num_batches_tracked: older checkpoints lack a newer buffer
        add_embedding_mean(state_dict, self.config.embedding_dim, prefix)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @property
    def embedding_mean_fitted(self) -> bool:
        """Whether :meth:`fit_embedding_mean` has run (or the weights came from a checkpoint)."""
        return int(self.embedding_mean_count) > 0

    def fit_embedding_mean(self, codes: Tensor, class_id: Tensor | None = None) -> None:
        """Set the embedding channels' origin to the mean of (N, E) training embeddings, and
        for ``embedding_start="class_mean"`` each class's origin to the mean of its codes
        (``class_id`` (N,); a class without codes gets the overall mean).

        The channels start near zero (:meth:`_init_weights`), so a fresh network predicts the
        mean shape code from its first step, instead of random codes several times larger than
        any real one that a small embedding weight takes epochs to pull in.
        """
        if codes.ndim != 2 or codes.shape[1] != self.embedding_mean.shape[0] or not len(codes):
            raise ValueError(
                f"fit_embedding_mean needs (N, {self.embedding_mean.shape[0]}) codes with N > 0, "
                f"got {tuple(codes.shape)}"
            )
        codes = codes.to(self.embedding_mean)
        self.embedding_mean.copy_(codes.mean(dim=0))
        self.embedding_mean_count.fill_(len(codes))
        if self.config.embedding_start != "class_mean":
            return
        if class_id is None or tuple(class_id.shape) != (len(codes),):
            raise ValueError(
                f"the class_mean embedding start needs the (N,) = ({len(codes)},) class ids of "
                "the codes"
            )
        means = self.embedding_mean.expand_as(self.embedding_class_mean).clone()
        for c in torch.unique(class_id).tolist():
            if 0 <= c < means.shape[0]:
                means[c] = codes[class_id.to(codes.device) == c].mean(dim=0)
        self.embedding_class_mean.copy_(means)

    def pose_decoding(self, depth: Tensor, intrinsics: Tensor | Any) -> PoseAnchor | None:
        """What decoding this network's outputs for ``depth`` (B, 1, H, W) needs (see
        :func:`~scenegrasp.encoding.pose_anchor.decode_anchor`)."""
        prior = self.scale_prior if self.uses_scale_prior else None
        return decode_anchor(self.config, depth, intrinsics, prior)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> SceneGraspNet:
        """``SceneGraspNet(preset_config(name, **overrides))``."""
        return cls(preset_config(name, **overrides))

    def fused(self) -> SceneGraspNet:
        """An eval-mode copy with every BatchNorm that follows a conv folded into its weights.

        Same outputs (to float rounding), 5-15% less CPU time here; for inference only: its
        state dict no longer matches the training layout, and training it would not train
        the folded statistics.
        """
        net = copy.deepcopy(self).eval()
        for module in net.modules():
            if not isinstance(module, nn.Sequential):
                continue
            children = list(module)
            for i in range(len(children) - 1):
                conv, bn = children[i], children[i + 1]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    module[i] = fuse_conv_bn_eval(conv, bn)
                    module[i + 1] = nn.Identity()
        return net

    def _init_weights(self) -> None:
        # He-normal (fan-in) convs and identity BN: the public code's default_init, which it
        # applies over the detectron2-style initialisation of its layers.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        # The heatmap starts at a prior of HEATMAP_PRIOR per pixel, not 0.5 (CenterNet, after
        # RetinaNet): nearly every pixel is background, and a start at 0.5 makes the first
        # steps of a focal loss all about the background.
        first = self.dense_heads.merges[0].predictor
        assert isinstance(first, nn.Conv2d) and first.bias is not None
        with torch.no_grad():
            first.bias[0] = -math.log((1.0 - HEATMAP_PRIOR) / HEATMAP_PRIOR)
        if self.config.embedding_start != "random":
            self._init_embedding_residual()
        if self.config.pose_encoding == "anchored":
            self._init_anchored_pose()
        if self.config.yaw_bins:
            self._init_yaw()

    def _init_embedding_residual(self) -> None:
        """Embedding channels start near zero: the code starts at ``embedding_mean``."""
        predictor = self.cell_heads.merges[0].predictor
        assert isinstance(predictor, nn.Conv2d) and predictor.bias is not None
        rows = slice(0, self.config.embedding_dim)
        with torch.no_grad():
            predictor.weight[rows] = torch.randn_like(predictor.weight[rows]) * 1e-3
            predictor.bias[rows] = 0.0

    def _init_anchored_pose(self) -> None:
        """Anchored pose channels start at 'the object sits at its cell, at the observed depth,
        of its class's median scale, facing along its ray': near-zero weights, and biases at
        identity rotation and zero offsets, so that early steps refine a sensible pose instead
        of undoing a random one."""
        predictor = self.cell_heads.merges[-1].predictor
        assert isinstance(predictor, nn.Conv2d) and predictor.bias is not None
        r = rotation_channels(self.config.rotation)
        pose = slice(predictor.out_channels - (r + 4), predictor.out_channels)
        identity = rotation_to_output(torch.eye(3), self.config.rotation)
        with torch.no_grad():
            # not exactly 0: the branches below would get no gradient in the first step
            predictor.weight[pose] = torch.randn_like(predictor.weight[pose]) * 1e-5
            predictor.bias[pose] = 0.0
            predictor.bias[pose.start : pose.start + r] = identity

    def _init_yaw(self) -> None:
        """The yaw channels start at uniform bins and zero residuals."""
        shared = self.config.shared_heads  # one predictor for all: yaw rows just before pose's
        predictor = self.cell_heads.merges[-1 if shared else -2].predictor
        assert isinstance(predictor, nn.Conv2d) and predictor.bias is not None
        end = predictor.out_channels - (pose_channels(self.config.rotation) if shared else 0)
        rows = slice(end - 2 * self.config.yaw_bins, end)
        with torch.no_grad():
            predictor.weight[rows] = torch.randn_like(predictor.weight[rows]) * 1e-4
            predictor.bias[rows] = 0.0

    def _embedding_origin(self, segmentation: Tensor, cell_class: list[Tensor]) -> Tensor:
        """What the embedding channels are residuals from: (1, E, 1, 1) the mean code, or for
        ``"class_mean"`` (B, E, H/8, W/8) the class means weighted by each cell's object-class
        probabilities (of the cell class head, else of the segmentation averaged over the
        cell), without a gradient into those logits."""
        if self.config.embedding_start != "class_mean":
            return self.embedding_mean.view(1, -1, 1, 1)
        logits = cell_class[0] if cell_class else F.avg_pool2d(segmentation, CELL_STRIDE)
        weights = torch.softmax(logits.detach()[:, 1:], dim=1)  # (B, C - 1, h, w), no background
        origin = weights.permute(0, 2, 3, 1) @ self.embedding_class_mean[1:]  # (B, h, w, E)
        return origin.permute(0, 3, 1, 2)

    def forward(self, rgb: Tensor, depth: Tensor) -> dict[str, Tensor]:
        """(B, 3, H, W) RGB in [0, 1] and (B, 1, H, W) depth (m) -> the maps of :data:`OUTPUT_KEYS`.

        H and W must be multiples of 32; the inputs are cast to the weights' dtype.
        """
        if not _exporting():
            check_scene_inputs(rgb, depth, values=self.config.check_inputs)
        dtype = self.rgb_mean.dtype
        x_rgb = (rgb.to(dtype) - self.rgb_mean) / self.rgb_std
        x_depth = depth.to(dtype) / self.config.depth_scale
        stem = torch.cat((self.rgb_stem(x_rgb), self.depth_stem(x_depth)), dim=1)
        # One ReLU for all heads: the public code applies it at the input of every head.
        pyramid = [F.relu(p) for p in self.fpn(self.trunk(stem))]
        heatmap_logits, segmentation, depth_out, *nocs = self.dense_heads(pyramid)
        embedding, *extra, pose = self.cell_heads(pyramid[-3:])
        cell_class = extra[:1] if self.config.class_head == "cell" else []
        yaw = extra[len(cell_class) :]
        embedding = embedding + self._embedding_origin(segmentation, cell_class)
        return {
            "heatmap_logits": heatmap_logits,
            "heatmap": torch.sigmoid(heatmap_logits),
            "segmentation": segmentation,
            "depth": depth_out * self.config.depth_scale,
            "embedding": embedding,
            "pose": pose,
            **({"nocs": nocs[0]} if nocs else {}),
            **({"cell_class": cell_class[0]} if cell_class else {}),
            **({"yaw": yaw[0]} if yaw else {}),
        }


def add_embedding_mean(state_dict: dict[str, Tensor], dim: int, prefix: str = "") -> None:
    """Checkpoints written before ``embedding_mean`` existed predicted the code directly: give
    their (in-place) ``state_dict`` a zero mean of length ``dim``, marked fitted, which is
    exactly what they computed. A state that has one, or is no SceneGrasp-Net's, is left alone."""
    key = prefix + "embedding_mean"
    if key in state_dict or prefix + "rgb_mean" not in state_dict:
        return
    state_dict[key] = torch.zeros(dim)
    state_dict[prefix + "embedding_mean_count"] = torch.ones((), dtype=torch.long)


def _exporting() -> bool:
    """True while tracing, scripting, compiling or exporting: no value-reading checks then."""
    return bool(torch.jit.is_tracing() or torch.jit.is_scripting() or torch.compiler.is_compiling())


def _shape(x: Any) -> str:
    return str(tuple(x.shape)) if isinstance(x, Tensor) else type(x).__name__


def check_scene_inputs(rgb: Tensor, depth: Tensor, *, values: bool = True) -> None:
    """Raise ``ValueError`` unless ``rgb`` (B, 3, H, W) and ``depth`` (B, 1, H, W) fit the net.

    Always checks types, shapes, floating dtype and H, W multiples of 32; with ``values`` also
    NaN/inf, RGB in [0, 1] and depth >= 0 (these read the tensors).
    """
    if not isinstance(rgb, Tensor) or rgb.ndim != 4 or rgb.shape[1] != 3:
        raise ValueError(f"rgb must be a (B, 3, H, W) tensor, got {_shape(rgb)}")
    b, _, h, w = rgb.shape
    if not isinstance(depth, Tensor) or tuple(depth.shape) != (b, 1, h, w):
        raise ValueError(
            f"depth must be a (B, 1, H, W) = ({b}, 1, {h}, {w}) tensor matching rgb, "
            f"got {_shape(depth)}"
        )
    for name, x in (("rgb", rgb), ("depth", depth)):
        if not x.is_floating_point():
            hint = " (for uint8 images use rgb.float() / 255)" if name == "rgb" else ""
            raise ValueError(f"{name} must be a floating-point tensor, got {x.dtype}{hint}")
    if h % SIZE_DIVISOR or w % SIZE_DIVISOR or h == 0 or w == 0:
        raise ValueError(
            f"image size H x W = {h} x {w}: both must be positive multiples of {SIZE_DIVISOR} "
            f"(the network's output stride); pad or resize rgb and depth"
        )
    if not values:
        return
    # One pass per tensor: NaN propagates through aminmax and fails every comparison below.
    lo, hi = (float(v) for v in torch.aminmax(rgb.detach()))
    if math.isnan(lo) or math.isnan(hi):
        raise ValueError("rgb contains NaN values")
    if not (lo >= 0.0 and hi <= 1.0):
        raise ValueError(f"rgb values must lie in [0, 1], got [{lo:.4g}, {hi:.4g}]")
    lo, hi = (float(v) for v in torch.aminmax(depth.detach()))
    if math.isnan(lo) or math.isnan(hi) or math.isinf(hi):
        raise ValueError("depth contains NaN or inf values; use 0 for pixels without a reading")
    if lo < 0.0:
        raise ValueError(f"depth must be >= 0 metres (0 = no reading), got a minimum of {lo:.4g}")
