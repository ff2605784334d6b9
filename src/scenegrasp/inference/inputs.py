"""The predictor's inputs, checked: colour, depth (its unit from its dtype) and intrinsics."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from scenegrasp.config import ScenegraspError
from scenegrasp.nocs.io import METRES_SUSPECT_MM, intrinsics_problem

#: A float depth whose valid median is above this (m) is taken for millimetres and refused.
FLOAT_DEPTH_MM_SUSPECT = 20.0


class InputError(ScenegraspError, ValueError):
    """An image, depth map, intrinsics or checkpoint the predictor cannot use."""


def prepare_rgb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8, or float in [0, 1] -> (H, W, 3) float32 in [0, 1]."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise InputError(f"rgb must have shape (H, W, 3), got {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(f"rgb is an empty image (shape {arr.shape}): check the image file")
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(f"rgb must be uint8 or float in [0, 1], got dtype {arr.dtype}")
    if not np.isfinite(arr).all():
        raise InputError("rgb has NaN or inf values (a float rgb must be finite, in [0, 1])")
    if arr.min(initial=0.0) < 0.0 or arr.max(initial=0.0) > 1.0:
        raise InputError("a float rgb must lie in [0, 1] (pass uint8 for 0-255 values)")
    return arr.astype(np.float32)


def prepare_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth -> float32 metres, 0 = no reading.

    ``uint16`` is read as millimetres (readings all below
    :data:`~scenegrasp.nocs.io.METRES_SUSPECT_MM` are refused as metres); a float array as
    metres (a valid median above :data:`FLOAT_DEPTH_MM_SUSPECT` is refused as millimetres).
    NaN, inf and negative values are refused (write 0 where there is no reading), and so is a
    depth without any reading (all zero). A trailing singleton channel is dropped. Cost: a min
    and a max over the depth (a max only for uint16) and a median over every 4th row and
    column (over every valid pixel when that sample has none).
    """
    arr = np.asarray(depth)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if arr.ndim != 2:
        raise InputError(f"depth must have shape (H, W), got {arr.shape}")
    if arr.size == 0:
        raise InputError(f"depth is an empty image (shape {arr.shape}): check the depth file")
    no_reading = (
        "depth is all zero (no reading in any pixel): check the units (uint16 millimetres or "
        "float metres) and the depth file"
    )
    if arr.dtype == np.uint16:
        top = int(arr.max())
        if top == 0:
            raise InputError(no_reading)
        if top < METRES_SUSPECT_MM:
            raise InputError(
                f"uint16 depth is read as millimetres, but its largest reading is {top}: this "
                "looks like metres (pass float metres, or multiply by 1000)"
            )
        return arr.astype(np.float32) / 1000.0
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(
            f"depth must be uint16 (millimetres) or float (metres), got dtype {arr.dtype}"
        )
    low, high = float(arr.min()), float(arr.max())  # NaN propagates through both
    if not (math.isfinite(low) and math.isfinite(high)):
        raise InputError("depth has NaN or inf values (use 0 for pixels without a reading)")
    if low < 0:
        raise InputError(
            f"depth has negative values (min {low:g}; use 0 for pixels without a reading)"
        )
    if high == 0:
        raise InputError(no_reading)
    sample = arr[::4, ::4]
    valid = sample[sample > 0]
    if valid.size == 0:
        valid = arr[arr > 0]
    median = float(np.median(valid))
    if median > FLOAT_DEPTH_MM_SUSPECT:
        raise InputError(
            f"float depth is read as metres, but its median is {median:g}: "
            "this looks like millimetres (divide by 1000, or pass a uint16 array)"
        )
    return arr.astype(np.float32)


def check_intrinsics(
    K: np.ndarray | Sequence[Sequence[float]], shape: tuple[int, int] | None = None
) -> np.ndarray:
    """(3, 3) pinhole K, finite, ``fx, fy > 0``, last row ``[0, 0, 1]`` (and, for an ``(H, W)``
    image ``shape``, the principal point inside it) -> float64 copy."""
    problem = intrinsics_problem(K, shape, "intrinsics K")
    if problem is not None:
        raise InputError(problem)
    return np.array(K, dtype=np.float64)
