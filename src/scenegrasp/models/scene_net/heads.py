"""The scene network's heads: semantic-FPN merges of the pyramid, and the pose channel layout.

A :class:`FPNMergeHead` (Panoptic-FPN's semantic head, as CenterSnap's ``SemSegFPNHead`` /
``PoseFPNHead``) brings every pyramid level to one common stride with ``log2(s / common)`` blocks
of 3x3 conv + BN + ReLU + 2x bilinear upsampling (one conv for the common level itself), sums them
and predicts with a 1x1 conv. A :class:`HeadGroup` holds the merges of several outputs read at one
stride, either one merge per output (the published layout) or one shared merge whose 1x1
predictor emits all outputs' channels (cheaper), and upsamples bilinearly to the output stride.

Pose channel layout (stride-8 ``pose`` map, channel dim ``R + 4``): ``[rotation (R) |
translation (3, m) | scale (1, m)]`` with R = 9 (``"9d"``) or 6 (``"6d"``); see
:func:`split_pose`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from scenegrasp.encoding.pose_channels import PoseParts, pose_channels, split_pose
from scenegrasp.models.scene_net.backbone import conv3x3_bn

__all__ = ["FPNMergeHead", "HeadGroup", "PoseParts", "pose_channels", "split_pose"]


class FPNMergeHead(nn.Module):
    """Merge pyramid levels at ``common_stride`` and predict: -> (B, out_channels, H/c, W/c).

    Args:
        in_strides: strides of the pyramid levels it reads, finest first (all >= common_stride).
        in_channels: their channels (the FPN width).
        conv_channels: width of the per-level conv blocks.
        out_channels: channels of the 1x1 predictor.
        common_stride: stride of the merged map and of the output.
        separable: depthwise-separable 3x3 convs.
    """

    def __init__(
        self,
        in_strides: Sequence[int],
        in_channels: int,
        conv_channels: int,
        out_channels: int,
        *,
        common_stride: int,
        separable: bool = False,
    ) -> None:
        super().__init__()
        branches = []
        for stride in in_strides:
            if stride < common_stride:
                raise ValueError(
                    f"level stride {stride} is finer than common_stride {common_stride}"
                )
            n_up = round(math.log2(stride // common_stride))
            layers: list[nn.Module] = []
            for k in range(max(1, n_up)):
                layers.append(
                    conv3x3_bn(
                        in_channels if k == 0 else conv_channels,
                        conv_channels,
                        separable=separable,
                        relu=True,
                    )
                )
                if n_up > 0:
                    layers.append(
                        nn.Upsample(scale_factor=2.0, mode="bilinear", align_corners=False)
                    )
            branches.append(nn.Sequential(*layers))
        self.branches = nn.ModuleList(branches)
        self.predictor = nn.Conv2d(conv_channels, out_channels, 1)

    def forward(self, features: Sequence[Tensor]) -> Tensor:
        """Pyramid levels matching ``in_strides`` (B, C, H/s, W/s) -> (B, out, H/c, W/c).

        The public heads read the FPN levels through a ReLU; the network applies it once for
        all heads, so ``features`` are expected already activated.
        """
        merged = [branch(x) for branch, x in zip(self.branches, features)]
        total = merged[0]
        for m in merged[1:]:
            total = total + m
        return self.predictor(total)


class HeadGroup(nn.Module):
    """Several outputs read from the pyramid at one stride, returned as a tuple.

    Each output ``i`` has ``out_channels[i]`` channels at stride ``common_stride / upsample``
    (``upsample`` > 1: bilinear, done once on the concatenated low-resolution predictions, which
    equals upsampling each output since the interpolation is per channel). ``shared=False``: one
    :class:`FPNMergeHead` per output (CenterSnap); ``True``: one merge whose predictor emits
    ``sum(out_channels)`` channels.
    """

    def __init__(
        self,
        out_channels: Sequence[int],
        *,
        in_strides: Sequence[int],
        in_channels: int,
        conv_channels: int,
        common_stride: int,
        upsample: int = 1,
        shared: bool = False,
        separable: bool = False,
    ) -> None:
        super().__init__()
        self.out_channels = [int(c) for c in out_channels]
        widths = [sum(self.out_channels)] if shared else self.out_channels
        self.merges = nn.ModuleList(
            FPNMergeHead(
                in_strides,
                in_channels,
                conv_channels,
                width,
                common_stride=common_stride,
                separable=separable,
            )
            for width in widths
        )
        self.upsample = int(upsample)

    def forward(self, features: Sequence[Tensor]) -> tuple[Tensor, ...]:
        """Pyramid levels -> one (B, out_channels[i], H', W') tensor per output."""
        predictions = [merge(features) for merge in self.merges]
        x = torch.cat(predictions, dim=1) if len(predictions) > 1 else predictions[0]
        if self.upsample > 1:
            x = F.interpolate(
                x, scale_factor=float(self.upsample), mode="bilinear", align_corners=False
            )
        return tuple(torch.split(x, self.out_channels, dim=1))
