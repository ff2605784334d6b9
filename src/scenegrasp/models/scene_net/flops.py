"""FLOP counting by forward hooks on ``Conv2d``, ``ConvTranspose2d`` and ``Linear`` (no deps).

One multiply-accumulate counts as 2 FLOPs; biases, normalisation, activations, pooling and
interpolation are not counted (they are a few percent of a conv net and memory-bound anyway).
Per call of a hooked module, with B the batch and ``groups`` the conv groups:

- ``Conv2d``: ``2 * (C_in / groups) * C_out * k_h * k_w * H_out * W_out * B``
- ``ConvTranspose2d``: ``2 * C_in * (C_out / groups) * k_h * k_w * H_in * W_in * B``
- ``Linear``: ``2 * in_features * out_features * (output elements / out_features)``

    count = count_flops(net, rgb, depth)
    count.total / 1e9, count.by_prefix(1)          # GFLOP, {"trunk": ..., "fpn": ..., ...}
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor, nn

__all__ = ["FlopCount", "count_flops", "module_flops"]


@dataclass
class FlopCount:
    """FLOPs of one forward pass: ``total`` and per hooked module (dotted name -> FLOPs)."""

    total: int = 0
    by_module: dict[str, int] = field(default_factory=dict)

    def by_prefix(self, depth: int = 1) -> dict[str, int]:
        """FLOPs summed over the first ``depth`` components of the module names."""
        sums: dict[str, int] = defaultdict(int)
        for name, flops in self.by_module.items():
            sums[".".join(name.split(".")[:depth])] += flops
        return dict(sums)


def module_flops(module: nn.Module, inputs: tuple[Any, ...], output: Tensor) -> int:
    """FLOPs of one call of a ``Conv2d`` / ``ConvTranspose2d`` / ``Linear``; 0 for others."""
    if isinstance(module, nn.Conv2d):
        per_output = (module.in_channels // module.groups) * math.prod(module.kernel_size)
        return 2 * per_output * output.numel()
    if isinstance(module, nn.ConvTranspose2d):
        x = inputs[0]
        per_input = (module.out_channels // module.groups) * math.prod(module.kernel_size)
        return 2 * per_input * x.numel()
    if isinstance(module, nn.Linear):
        return 2 * module.in_features * output.numel()
    return 0


def count_flops(model: nn.Module, *args: Any, **kwargs: Any) -> FlopCount:
    """Run ``model(*args, **kwargs)`` once without gradients and count its FLOPs.

    A module called several times is counted every time. The model's train/eval mode is left
    as it is (the count does not depend on it for these layers).
    """
    count = FlopCount()
    names = {m: name for name, m in model.named_modules()}

    def hook(module: nn.Module, inputs: tuple[Any, ...], output: Tensor) -> None:
        flops = module_flops(module, inputs, output)
        name = names.get(module, type(module).__name__)
        count.by_module[name] = count.by_module.get(name, 0) + flops
        count.total += flops

    handles = [
        m.register_forward_hook(hook)
        for m in model.modules()
        if isinstance(m, nn.Conv2d | nn.ConvTranspose2d | nn.Linear)
    ]
    try:
        with torch.no_grad():
            model(*args, **kwargs)
    finally:
        for handle in handles:
            handle.remove()
    return count
