"""Pinhole camera maths on numpy arrays (``u`` = column, ``v`` = row, z-depth in metres)."""

from __future__ import annotations

import numpy as np

__all__ = ["backproject"]


def backproject(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(M, 3) float64 camera-frame points ``z K^-1 [u, v, 1]`` of (M,) pixels with z-depth ``z``
    through the (3, 3) zero-skew ``K``."""
    z = np.asarray(z, dtype=np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack((x, y, z), axis=1)
