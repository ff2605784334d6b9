"""Linear warm-up then polynomial decay, stepped per optimiser step."""

from __future__ import annotations

import torch
from torch.optim.lr_scheduler import LRScheduler


class WarmupPolynomialLR(LRScheduler):
    """Linear warm-up from ``warmup_start_factor`` to 1 over ``warmup_steps``, then polynomial
    decay ``(1 - (step - warmup) / (total - warmup)) ** power`` down to ``min_factor``.

    Stepped once per optimiser step (``scheduler_interval: step``). Its state (``last_epoch``
    and the settings) is plain numbers: checkpoints load with ``weights_only``.
    """

    def __init__(
        self,
        optimizer: torch.optim.Optimizer,
        total_steps: int,
        warmup_steps: int = 0,
        power: float = 0.9,
        warmup_start_factor: float = 1e-3,
        min_factor: float = 0.0,
        last_epoch: int = -1,
    ) -> None:
        if int(total_steps) < 1 or not 0 <= int(warmup_steps) <= int(total_steps):
            raise ValueError(
                f"need total_steps >= 1 and 0 <= warmup_steps <= total_steps, got "
                f"{total_steps}, {warmup_steps}"
            )
        self.total_steps = int(total_steps)
        self.warmup_steps = int(warmup_steps)
        self.power = float(power)
        self.warmup_start_factor = float(warmup_start_factor)
        self.min_factor = float(min_factor)
        super().__init__(optimizer, last_epoch)

    def factor(self, step: int) -> float:
        """The LR multiplier after ``step`` optimiser steps."""
        if step < self.warmup_steps:
            a = step / self.warmup_steps
            return self.warmup_start_factor + (1.0 - self.warmup_start_factor) * a
        span = max(self.total_steps - self.warmup_steps, 1)
        progress = min(max(step - self.warmup_steps, 0) / span, 1.0)
        return max((1.0 - progress) ** self.power, self.min_factor)

    def get_lr(self) -> list[float]:  # type: ignore[override]
        f = self.factor(self.last_epoch)
        return [float(base) * f for base in self.base_lrs]
