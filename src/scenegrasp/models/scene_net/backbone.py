"""The scene network's backbone: RGB and depth stems, one shared ResNet trunk, and an FPN.

Layout as in CenterSnap's public ``simnet`` code (REFERENCE section 5)::

    rgb   (B, 3, H, W) -> RGBStem   -> (B, C_rgb, H/4, W/4)  \
                                                              cat -> ResNetTrunk -> c2..c5 -> FPN
    depth (B, 1, H, W) -> DepthStem -> (B, C_d, H/4, W/4)    /         strides 4, 8, 16, 32

Every convolution is followed by BatchNorm (conv bias off). ``separable=True`` replaces each 3x3
convolution after the stems (trunk blocks, FPN smoothing) by a depthwise 3x3 + pointwise 1x1 pair,
the building block of the real-time CPU preset. Modules exchange tuples of tensors, never dicts,
so that tracing and ONNX export see a static graph.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch.nn.functional as F
from torch import Tensor, nn

__all__ = [
    "FPN",
    "BasicBlock",
    "Bottleneck",
    "DepthStem",
    "PreactResidualBlock",
    "RGBStem",
    "ResNetTrunk",
    "conv3x3_bn",
    "conv_bn",
]


def conv_bn(
    in_channels: int,
    out_channels: int,
    kernel_size: int,
    *,
    stride: int = 1,
    dilation: int = 1,
    groups: int = 1,
    relu: bool = False,
) -> nn.Sequential:
    """``Conv2d`` ("same" padding, no bias) + ``BatchNorm2d`` (+ ``ReLU``)."""
    padding = dilation * (kernel_size - 1) // 2
    layers: list[nn.Module] = [
        nn.Conv2d(
            in_channels,
            out_channels,
            kernel_size,
            stride=stride,
            padding=padding,
            dilation=dilation,
            groups=groups,
            bias=False,
        ),
        nn.BatchNorm2d(out_channels),
    ]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def conv3x3_bn(
    in_channels: int,
    out_channels: int,
    *,
    stride: int = 1,
    separable: bool = False,
    relu: bool = False,
) -> nn.Sequential:
    """A 3x3 conv + BN (+ ReLU); ``separable``: depthwise 3x3 + BN + ReLU, then 1x1 + BN."""
    if not separable:
        return conv_bn(in_channels, out_channels, 3, stride=stride, relu=relu)
    layers = [
        conv_bn(in_channels, in_channels, 3, stride=stride, groups=in_channels, relu=True),
        conv_bn(in_channels, out_channels, 1, relu=relu),
    ]
    return nn.Sequential(*layers)


class RGBStem(nn.Module):
    """7x7 stride-2 conv + BN + ReLU + 3x3 stride-2 max-pool: (B, 3, H, W) -> (B, C, H/4, W/4)."""

    def __init__(self, out_channels: int, in_channels: int = 3) -> None:
        super().__init__()
        self.conv = conv_bn(in_channels, out_channels, 7, stride=2, relu=True)
        self.pool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.out_channels = out_channels

    def forward(self, x: Tensor) -> Tensor:
        return self.pool(self.conv(x))


class PreactResidualBlock(nn.Module):
    """Pre-activation basic block: BN-ReLU-conv3x3-BN-ReLU-conv3x3 + (1x1 conv) shortcut.

    (B, C_in, h, w) -> (B, C_out, h, w); the output is not normalised (as in the public code, which
    runs it on the depth stem's output with dilation 5 to widen its receptive field).
    """

    def __init__(self, in_channels: int, out_channels: int, dilation: int = 1) -> None:
        super().__init__()
        self.preact = nn.Sequential(nn.BatchNorm2d(in_channels), nn.ReLU())
        self.conv1 = conv_bn(in_channels, out_channels, 3, dilation=dilation, relu=True)
        self.conv2 = nn.Conv2d(
            out_channels, out_channels, 3, padding=dilation, dilation=dilation, bias=False
        )
        self.shortcut: nn.Module = (
            nn.Conv2d(in_channels, out_channels, 1, bias=False)
            if in_channels != out_channels
            else nn.Identity()
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.conv2(self.conv1(self.preact(x))) + self.shortcut(x)


class DepthStem(nn.Module):
    """Depth branch to stride 4: (B, 1, H, W) normalised depth -> (B, C, H/4, W/4).

    A stem of the RGB stem's shape with ``stem_channels`` outputs, then, if ``refine_channels`` > 0,
    a dilated :class:`PreactResidualBlock` to ``refine_channels`` (the public code: 1 stem channel,
    refined to 32 with dilation 5).
    """

    def __init__(self, stem_channels: int, refine_channels: int = 0, dilation: int = 1) -> None:
        super().__init__()
        self.stem = RGBStem(stem_channels, in_channels=1)
        self.refine: nn.Module = (
            PreactResidualBlock(stem_channels, refine_channels, dilation)
            if refine_channels > 0
            else nn.Identity()
        )
        self.out_channels = refine_channels if refine_channels > 0 else stem_channels

    def forward(self, x: Tensor) -> Tensor:
        return self.refine(self.stem(x))


class BasicBlock(nn.Module):
    """ResNet-18/34 block: two 3x3 convs + shortcut. (B, C_in, h, w) -> (B, C_out, h/s, w/s)."""

    def __init__(
        self, in_channels: int, out_channels: int, *, stride: int = 1, separable: bool = False
    ) -> None:
        super().__init__()
        self.conv1 = conv3x3_bn(
            in_channels, out_channels, stride=stride, separable=separable, relu=True
        )
        self.conv2 = conv3x3_bn(out_channels, out_channels, separable=separable)
        self.shortcut: nn.Module = (
            conv_bn(in_channels, out_channels, 1, stride=stride)
            if stride != 1 or in_channels != out_channels
            else nn.Identity()
        )

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.conv2(self.conv1(x)) + self.shortcut(x), inplace=True)


class Bottleneck(nn.Module):
    """ResNet-50 block: 1x1 -> 3x3 -> 1x1 + shortcut. (B, C_in, h, w) -> (B, C_out, h/s, w/s).

    ``stride_in_1x1``: the stride sits on the first 1x1 conv (original MSRA ResNet, what the public
    code uses), else on the 3x3 conv (torchvision).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        *,
        bottleneck_channels: int,
        stride: int = 1,
        stride_in_1x1: bool = True,
        separable: bool = False,
    ) -> None:
        super().__init__()
        stride_1x1, stride_3x3 = (stride, 1) if stride_in_1x1 else (1, stride)
        self.conv1 = conv_bn(in_channels, bottleneck_channels, 1, stride=stride_1x1, relu=True)
        self.conv2 = conv3x3_bn(
            bottleneck_channels,
            bottleneck_channels,
            stride=stride_3x3,
            separable=separable,
            relu=True,
        )
        self.conv3 = conv_bn(bottleneck_channels, out_channels, 1)
        self.shortcut: nn.Module = (
            conv_bn(in_channels, out_channels, 1, stride=stride)
            if stride != 1 or in_channels != out_channels
            else nn.Identity()
        )

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.conv3(self.conv2(self.conv1(x))) + self.shortcut(x), inplace=True)


class ResNetTrunk(nn.Module):
    """Four ResNet stages on the stride-4 stem features: -> (c2, c3, c4, c5) at strides 4..32.

    Stage ``i`` has ``blocks_per_stage[i]`` blocks and ``stage_widths[i]`` output channels; its
    first block strides by 2 except in the first stage. ``bottleneck_widths`` are the inner widths
    of ``block="bottleneck"`` (ignored by ``"basic"``).
    """

    def __init__(
        self,
        in_channels: int,
        *,
        block: str,
        blocks_per_stage: Sequence[int],
        stage_widths: Sequence[int],
        bottleneck_widths: Sequence[int] = (),
        stride_in_1x1: bool = True,
        separable: bool = False,
    ) -> None:
        super().__init__()
        if block not in ("basic", "bottleneck"):
            raise ValueError(f"block must be 'basic' or 'bottleneck', got {block!r}")
        stages = []
        channels = in_channels
        for i, (n_blocks, width) in enumerate(zip(blocks_per_stage, stage_widths)):
            blocks: list[nn.Module] = []
            for j in range(n_blocks):
                stride = 2 if (i > 0 and j == 0) else 1
                if block == "basic":
                    blocks.append(BasicBlock(channels, width, stride=stride, separable=separable))
                else:
                    blocks.append(
                        Bottleneck(
                            channels,
                            width,
                            bottleneck_channels=bottleneck_widths[i],
                            stride=stride,
                            stride_in_1x1=stride_in_1x1,
                            separable=separable,
                        )
                    )
                channels = width
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.ModuleList(stages)
        self.out_channels = tuple(int(w) for w in stage_widths)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(B, C_in, H/4, W/4) -> c2 (H/4), c3 (H/8), c4 (H/16), c5 (H/32)."""
        features = []
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return features[0], features[1], features[2], features[3]


class FPN(nn.Module):
    """Feature pyramid: lateral 1x1 conv + BN, top-down nearest 2x upsampling summed in, then a
    3x3 smoothing conv + BN per level (detectron2's FPN, as in the public code; no activation).

    ``in_channels`` are the channels of the trunk features at strides 4, 8, 16, 32 (c2..c5);
    levels below ``first_level`` (2 = stride 4, 3 = stride 8) are not built. Outputs
    ``(p_first, ..., p5)``, each (B, out_channels, H/s, W/s).
    """

    def __init__(
        self,
        in_channels: Sequence[int],
        out_channels: int,
        *,
        first_level: int = 2,
        separable: bool = False,
    ) -> None:
        super().__init__()
        if len(in_channels) != 4 or first_level not in (2, 3):
            raise ValueError("FPN takes the four trunk levels c2..c5 and first_level 2 or 3")
        self.first_level = first_level
        used = list(in_channels)[first_level - 2 :]
        self.lateral = nn.ModuleList(conv_bn(c, out_channels, 1) for c in used)
        self.smooth = nn.ModuleList(
            conv3x3_bn(out_channels, out_channels, separable=separable) for _ in used
        )
        self.out_channels = out_channels
        self.strides = tuple(2**level for level in range(first_level, 6))

    def forward(self, features: Sequence[Tensor]) -> list[Tensor]:
        """(c2, c3, c4, c5) -> [p_first, ..., p5], finest first."""
        used = list(features)[self.first_level - 2 :]
        laterals = [conv(f) for conv, f in zip(self.lateral, used)]
        merged = [laterals[-1]]
        for lateral in laterals[-2::-1]:
            merged.append(lateral + F.interpolate(merged[-1], scale_factor=2.0, mode="nearest"))
        merged.reverse()
        return [smooth(m) for smooth, m in zip(self.smooth, merged)]
