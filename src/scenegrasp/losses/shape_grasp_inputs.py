"""The checks of stage 1's outputs and batches before a loss or metric reads them: keys, shapes, dtypes, values."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor

# Shape patterns: symbols are bound on first use and must agree afterwards.
OUTPUT_SPEC: dict[str, tuple[str | int, ...]] = {
    "points": ("B", "N", 3),
    "grasp_logit": ("B", "N"),
    "width_logits": ("B", "N", "K"),
    "baseline": ("B", "N", 3),
    "approach": ("B", "N", 3),
}


BATCH_SPEC: dict[str, tuple[str | int, ...]] = {
    "points": ("B", "P", 3),
    "scale": ("B",),
    "category": ("B",),
    "gt_points": ("B", "M", 3),
    "gt_success": ("B", "M"),
    "gt_approach": ("B", "M", 3),
    "gt_baseline": ("B", "M", 3),
    "gt_width": ("B", "M"),
    "gt_width_bin": ("B", "M"),
}


_INTEGER_KEYS = ("category", "gt_width_bin")

LOSS_BATCH_KEYS = (
    "scale",
    "gt_points",
    "gt_success",
    "gt_approach",
    "gt_baseline",
    "gt_width",
    "gt_width_bin",
)


_GRASP_HEADS = ("grasp_logit", "width_logits", "approach", "baseline")


def _check_shape(name: str, t: Any, pattern: tuple[str | int, ...], dims: dict[str, int]) -> None:
    if not isinstance(t, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
    shown = "(" + ", ".join(str(p) for p in pattern) + ("," if len(pattern) == 1 else "") + ")"
    if t.ndim != len(pattern):
        raise ValueError(f"{name} must have shape {shown}, got {tuple(t.shape)}")
    for size, sym in zip(t.shape, pattern):
        if isinstance(sym, int):
            ok = size == sym
        else:
            ok = dims.setdefault(sym, size) == size
        if not ok:
            bound = ", ".join(f"{k}={v}" for k, v in dims.items())
            raise ValueError(f"{name} must have shape {shown} ({bound}), got {tuple(t.shape)}")


def validate_shape_grasp_inputs(
    output: Any,
    batch: Mapping[str, Tensor] | None,
    output_keys: Sequence[str] = tuple(OUTPUT_SPEC),
    batch_keys: Sequence[str] = (),
    n_width_bins: int | None = None,
    max_width: float | None = None,
) -> None:
    """Check shapes, dtypes and values of a prediction and a batch; raise ValueError naming the
    offending tensor.

    Checks: the shape patterns of :data:`OUTPUT_SPEC` / :data:`BATCH_SPEC` (one B, one N, ...),
    integer dtype of ``category`` and ``gt_width_bin``, every floating tensor finite, ``scale > 0``,
    ``gt_success`` in {0, 1}, ``gt_width_bin`` in [-1, n_width_bins), ``gt_width`` >= 0 and
    within [0, max_width] where it has a bin. All value checks are reduced to one tensor first: one host sync in total.
    """
    dims: dict[str, int] = {}
    if n_width_bins is not None:
        dims["K"] = n_width_bins
    named: dict[str, Tensor] = {}
    for key in output_keys:
        t = getattr(output, key, None)
        if t is None:
            raise ValueError(f"the prediction has no tensor {key!r}")
        _check_shape(f"output.{key}", t, OUTPUT_SPEC[key], dims)
        named[f"output.{key}"] = t
    for key in batch_keys:
        if batch is None or key not in batch:
            raise ValueError(f"the batch has no tensor {key!r}")
        _check_shape(f"batch[{key!r}]", batch[key], BATCH_SPEC[key], dims)
        named[f"batch[{key!r}]"] = batch[key]
    for key in _INTEGER_KEYS:
        name = f"batch[{key!r}]"
        if name in named and (named[name].is_floating_point() or named[name].dtype == torch.bool):
            raise ValueError(f"{name} must be an integer tensor, got {named[name].dtype}")

    checks: list[tuple[str, Tensor]] = [
        (f"{name} has NaN or infinite values", torch.isfinite(t).all())
        for name, t in named.items()
        if t.is_floating_point()
    ]
    if batch is not None:
        if "scale" in batch_keys:
            checks.append(("batch['scale'] must be > 0", (batch["scale"] > 0).all()))
        if "gt_success" in batch_keys:
            s = batch["gt_success"]
            checks.append(("batch['gt_success'] must be 0 or 1", ((s == 0) | (s == 1)).all()))
        if "gt_width_bin" in batch_keys and "K" in dims:
            wb = batch["gt_width_bin"]
            msg = f"batch['gt_width_bin'] must be in [-1, {dims['K']})"
            checks.append((msg, ((wb >= -1) & (wb < dims["K"])).all()))
        if "gt_width" in batch_keys and max_width is not None:
            # points without a width bin keep their distance to the opposite side (or 0), which
            # may exceed the gripper's opening: only binned widths must fit in it
            w = batch["gt_width"]
            binned = (
                batch["gt_width_bin"] >= 0
                if "gt_width_bin" in batch
                else torch.ones_like(w, dtype=torch.bool)
            )
            msg = f"batch['gt_width'] must be >= 0, and <= {max_width} m where gt_width_bin >= 0"
            checks.append((msg, ((w >= 0) & (~binned | (w <= max_width + 1e-6))).all()))
    if checks:
        ok = torch.stack([c for _, c in checks]).cpu().tolist()
        failed = [msg for (msg, _), good in zip(checks, ok) if not good]
        if failed:
            raise ValueError("; ".join(failed))
