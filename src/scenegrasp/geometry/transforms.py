"""4x4 homogeneous transforms of posed objects."""

from __future__ import annotations

import numpy as np

__all__ = ["similarity_matrix"]


def similarity_matrix(
    rotation: np.ndarray, translation: np.ndarray, scale: float = 1.0
) -> np.ndarray:
    """(4, 4) ``[[s R, t], [0, 1]]``: ``p -> t + R (s p)`` (rigid for ``scale = 1``).

    Args:
        rotation: (3, 3); translation: (3,); scale: the uniform scale ``s``.
    """
    out = np.eye(4)
    out[:3, :3] = scale * np.asarray(rotation, dtype=np.float64)
    out[:3, 3] = translation
    return out
