"""The scene network's settings, checked, and its two presets (paper, fast)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from scenegrasp.config import dataclass_from_config
from scenegrasp.encoding.pose_anchor import check_pose_encoding
from scenegrasp.encoding.rotation import rotation_channels

PRESETS: tuple[str, ...] = ("paper", "fast")

#: What an anchored scale channel is relative to (``scale_encoding``).
SCALE_ENCODINGS: tuple[str, ...] = ("class_prior", "apparent")

#: What the NOCS-map fit gives a detection (``nocs_pose``).
NOCS_POSES: tuple[str, ...] = ("rotation", "all")

#: How the embedding channels start (:class:`SceneGraspNetConfig`).
EMBEDDING_STARTS: tuple[str, ...] = ("mean", "class_mean", "random")

#: Where a detection's class is read (:class:`SceneGraspNetConfig`).
CLASS_HEADS: tuple[str, ...] = ("segmentation", "cell")

IMAGENET_MEAN = (0.485, 0.456, 0.406)

IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class SceneGraspNetConfig:
    """Every size of the scene network; the defaults are the ``paper`` preset.

    Attributes:
        rgb_stem_channels: output channels of the RGB stem (7x7/2 conv + max-pool).
        depth_stem_channels: output channels of the depth stem (same shape as the RGB stem).
        depth_refine_channels: a dilated pre-activation residual block after the depth stem
            widens it to this many channels; 0: none.
        depth_refine_dilation: that block's dilation.
        block: ``"basic"`` (ResNet-18/34) or ``"bottleneck"`` (ResNet-50) trunk blocks.
        blocks_per_stage: blocks of the four stages (strides 4, 8, 16, 32).
        stage_widths: output channels of the four stages.
        bottleneck_widths: inner widths of the bottleneck blocks (ignored by ``"basic"``).
        stride_in_1x1: bottleneck stride on the first 1x1 conv (MSRA, the public code) or on
            the 3x3 conv.
        separable: depthwise-separable 3x3 convs in the trunk, FPN and heads (not the stems).
        fpn_channels: channels of the pyramid levels.
        dense_head_channels: conv width of the full-resolution heads' merges.
        cell_head_channels: conv width of the stride-8 heads' merges.
        dense_head_stride: the full-resolution heads merge the pyramid at this stride (4 or 8)
            and are upsampled bilinearly to full resolution; 8 also drops the FPN's p2.
        shared_heads: one merge per head group (full-resolution / stride 8) whose predictor
            emits all its outputs, instead of one merge per output.
        num_classes: semantic classes including background (NOCS: 7).
        embedding_dim: E, the shape-grasp embedding (the stage-1 AE's).
        rotation: ``"9d"`` or ``"6d"`` rotation channels of ``pose``.
        pose_encoding: what the ``pose`` channels hold: ``"anchored"`` (offsets from the cell,
            its observed depth and its viewing ray; :mod:`~scenegrasp.models.scene_net.
            pose_anchor`) or ``"absolute"`` (the paper's camera-frame t and scale in metres).
        scale_encoding: an anchored network's scale channel: ``"class_prior"`` (log of the
            scale over the median training scale of the class, the ``scale_prior`` buffer,
            fitted when training starts) or ``"apparent"`` (over the centre's depth).
        nocs_head: a dense head of 3 more channels, ``nocs`` (B, 3, H, W): each pixel's
            canonical coordinates (the NOCS map), from which decoding fits the pose to the
            observed depth (:mod:`~scenegrasp.encoding.nocs_fit`).
        nocs_pose: what that fit gives a detection: ``"rotation"`` (t and scale stay the pose
            head's) or ``"all"`` (rotation, translation and scale).
        embedding_start: ``"mean"`` (the embedding channels start near zero, as residuals from
            the mean training code, the ``embedding_mean`` buffer fitted when training starts),
            ``"class_mean"`` (residuals from the mean training code of each cell's class, the
            ``embedding_class_mean`` rows weighted by the network's own class probabilities
            there, held constant for the gradient) or ``"random"`` (the public code's
            He-normal start, predicting the code directly).
        class_head: where decoding reads a detection's class: ``"segmentation"`` (the paper:
            the dense segmentation logits around the peak) or ``"cell"`` (a ``cell_class``
            output of the stride-8 heads, which read the coarser, wider-context levels p3-p5,
            trained at every cell with the class of the cell's centre pixel).
        yaw_bins: K > 0 adds a ``yaw`` output of 2K channels at stride 8 (K bin logits, K
            residuals; :mod:`~scenegrasp.encoding.yaw_bins`) whose best bin replaces the
            regressed yaw of the classes without a symmetry axis; 0: the rotation channels alone.
        depth_scale: depth is divided by this (m) on input, and the depth head's output
            multiplied by it. 0.255: the public code feeds millimetres / 255.
        rgb_mean: per-channel mean subtracted from the [0, 1] RGB input (ImageNet).
        rgb_std: per-channel std the RGB input is divided by (ImageNet).
        check_inputs: refuse NaN/inf, RGB outside [0, 1] and negative depth (shapes and dtype
            are always checked).

    Lists (as Hydra gives them) are accepted for the tuples.
    """

    rgb_stem_channels: int = 32
    depth_stem_channels: int = 1
    depth_refine_channels: int = 32
    depth_refine_dilation: int = 5
    block: str = "bottleneck"
    blocks_per_stage: tuple[int, ...] = (3, 4, 6, 3)
    stage_widths: tuple[int, ...] = (64, 128, 256, 512)
    bottleneck_widths: tuple[int, ...] = (32, 64, 128, 256)
    stride_in_1x1: bool = True
    separable: bool = False
    fpn_channels: int = 64
    dense_head_channels: int = 32
    cell_head_channels: int = 32
    dense_head_stride: int = 4
    shared_heads: bool = False
    num_classes: int = 7
    embedding_dim: int = 128
    rotation: str = "9d"
    pose_encoding: str = "anchored"
    scale_encoding: str = "class_prior"
    nocs_head: bool = False
    nocs_pose: str = "rotation"
    embedding_start: str = "mean"
    class_head: str = "segmentation"
    yaw_bins: int = 0
    depth_scale: float = 0.255
    rgb_mean: tuple[float, ...] = IMAGENET_MEAN
    rgb_std: tuple[float, ...] = IMAGENET_STD
    check_inputs: bool = True

    def __post_init__(self) -> None:
        for name in ("blocks_per_stage", "stage_widths", "bottleneck_widths"):
            value = tuple(int(v) for v in getattr(self, name))
            if len(value) != 4 or min(value) < 1:
                raise ValueError(f"{name} must be 4 positive ints (one per stage), got {value}")
            object.__setattr__(self, name, value)
        for name in ("rgb_mean", "rgb_std"):
            floats = tuple(float(v) for v in getattr(self, name))
            if len(floats) != 3:
                raise ValueError(f"{name} must be 3 floats (R, G, B), got {floats}")
            object.__setattr__(self, name, floats)
        if min(self.rgb_std) <= 0:
            raise ValueError(f"rgb_std must be positive, got {self.rgb_std}")
        positive = (
            "rgb_stem_channels",
            "depth_stem_channels",
            "depth_refine_dilation",
            "fpn_channels",
            "dense_head_channels",
            "cell_head_channels",
            "num_classes",
            "embedding_dim",
        )
        for name in (*positive, "depth_refine_channels", "yaw_bins"):
            value = getattr(self, name)
            minimum = 0 if name in ("depth_refine_channels", "yaw_bins") else 1
            if isinstance(value, bool) or int(value) != value or value < minimum:
                raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.block not in ("basic", "bottleneck"):
            raise ValueError(f"block must be 'basic' or 'bottleneck', got {self.block!r}")
        if self.dense_head_stride not in (4, 8):
            raise ValueError(f"dense_head_stride must be 4 or 8, got {self.dense_head_stride!r}")
        rotation_channels(self.rotation)  # raises for an unknown representation
        check_pose_encoding(self.pose_encoding)
        if self.scale_encoding not in SCALE_ENCODINGS:
            raise ValueError(
                f"scale_encoding must be one of {SCALE_ENCODINGS}, got {self.scale_encoding!r}"
            )
        if self.nocs_pose not in NOCS_POSES:
            raise ValueError(f"nocs_pose must be one of {NOCS_POSES}, got {self.nocs_pose!r}")
        object.__setattr__(self, "nocs_head", bool(self.nocs_head))
        if self.embedding_start not in EMBEDDING_STARTS:
            raise ValueError(
                f"embedding_start must be one of {EMBEDDING_STARTS}, got {self.embedding_start!r}"
            )
        if self.class_head not in CLASS_HEADS:
            raise ValueError(f"class_head must be one of {CLASS_HEADS}, got {self.class_head!r}")
        if not float(self.depth_scale) > 0:
            raise ValueError(f"depth_scale must be positive metres, got {self.depth_scale!r}")
        object.__setattr__(self, "depth_scale", float(self.depth_scale))

    @classmethod
    def paper(cls, **overrides: Any) -> SceneGraspNetConfig:
        """The published layout (CenterSnap's ``simnet`` code, ``num_filters_scale=4``).

        RGB stem 32 ch; depth stem 1 ch + dilated (5) pre-activation block to 32; ResNet-50-style
        bottleneck trunk [3, 4, 6, 3], widths 64/128/256/512, inner 32/64/128/256, stride in
        the 1x1; FPN 64; five separate semantic-FPN heads of width 32 (heatmap, segmentation,
        depth at stride 4 -> x4 bilinear; embedding, pose at stride 8 from p3-p5).
        """
        return replace(cls(), **overrides)

    @classmethod
    def fast(cls, **overrides: Any) -> SceneGraspNetConfig:
        """Real-time CPU design: 2.2 GFLOP at 640x480 (the paper layout: 15.5).

        Narrow stems (RGB 16 + depth 8, no refinement block), a ResNet-18-style BasicBlock trunk
        [1, 1, 2, 1] of widths 16/32/64/128 (plain 3x3 convs ran faster per FLOP on CPU than
        depthwise-separable ones), FPN 32, two shared head groups (stride 4, width 16: heatmap,
        segmentation, depth; stride 8, width 32: embedding, pose); class-mean embedding start.
        """
        fast = cls(
            rgb_stem_channels=16,
            depth_stem_channels=8,
            depth_refine_channels=0,
            block="basic",
            blocks_per_stage=(1, 1, 2, 1),
            stage_widths=(16, 32, 64, 128),
            separable=False,
            fpn_channels=32,
            dense_head_channels=16,
            cell_head_channels=32,
            shared_heads=True,
            embedding_start="class_mean",
        )
        return replace(fast, **overrides)


def preset_config(name: str, **overrides: Any) -> SceneGraspNetConfig:
    """The config of preset ``name`` (:data:`PRESETS`) with field ``overrides``."""
    if name not in PRESETS:
        raise ValueError(f"unknown scene network preset {name!r}; choose one of {PRESETS}")
    factory = SceneGraspNetConfig.paper if name == "paper" else SceneGraspNetConfig.fast
    return factory(**overrides)


def _net_config(value: SceneGraspNetConfig | Mapping[str, Any] | None) -> SceneGraspNetConfig:
    return dataclass_from_config(SceneGraspNetConfig, value, "scene network")
