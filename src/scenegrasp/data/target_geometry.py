"""The geometry of stage-2 targets: stride cells, mask moments, the heatmap Gaussian, the canonical rotation of symmetric objects."""

from __future__ import annotations

import math

import numpy as np

from scenegrasp.nocs.frame import NocsInstance
from scenegrasp.objects.categories import ID_TO_CATEGORY, get_category

#: Floor of the heatmap covariance's eigenvalues (px^2): a Gaussian narrower than a pixel is not
#: representable on the pixel grid, and a one-pixel-wide mask has a singular covariance.
MIN_VARIANCE = 1.0

_WINDOW_SIGMAS = 6.0

_MUG_ID = get_category("mug").nocs_id


def cell_centres(shape: tuple[int, int], stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample pixels of the stride cells of an (H, W) image: rows (H/s,) and columns (W/s,).

    Cell ``(i, j)`` samples pixel ``(rows[i], cols[j]) = (i s + s // 2, j s + s // 2)``.
    """
    h, w = shape
    half = stride // 2
    return np.arange(h // stride) * stride + half, np.arange(w // stride) * stride + half


def mask_moments(us: np.ndarray, vs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (2,) and unbiased covariance (2, 2) of pixel coordinates, in (u, v) order.

    Args:
        us: (n,) columns of the pixels; vs: (n,) their rows. One pixel has zero covariance.
    """
    coords = np.stack([us, vs]).astype(np.float64)
    mean = coords.mean(axis=1)
    cov = np.cov(coords) if coords.shape[1] > 1 else np.zeros((2, 2))
    return mean, cov


def _floor_eigenvalues(cov: np.ndarray, floor: float) -> np.ndarray:
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    values = np.maximum(values, floor)
    return (vectors * values) @ vectors.T


def render_gaussian(
    mean_uv: np.ndarray, cov: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, tuple[int, int]]:
    """One instance's heatmap: a Gaussian on the pixel grid, maximum over the grid exactly 1.

    Args:
        mean_uv: (2,) centre (u, v) in pixels.
        cov: (2, 2) covariance in (u, v) order (eigenvalues floored at :data:`MIN_VARIANCE`).
        shape: (H, W) of the image.

    Returns:
        (H, W) float32 heatmap (0 beyond 6 marginal standard deviations) and the (u, v) pixel
        of its maximum.
    """
    h, w = shape
    cov = _floor_eigenvalues(np.asarray(cov, dtype=np.float64), MIN_VARIANCE)
    inv = np.linalg.inv(cov)
    mu_u, mu_v = (float(x) for x in mean_uv)
    reach_u = _WINDOW_SIGMAS * math.sqrt(cov[0, 0])
    reach_v = _WINDOW_SIGMAS * math.sqrt(cov[1, 1])
    u0, u1 = max(0, math.floor(mu_u - reach_u)), min(w, math.ceil(mu_u + reach_u) + 1)
    v0, v1 = max(0, math.floor(mu_v - reach_v)), min(h, math.ceil(mu_v + reach_v) + 1)
    du = (np.arange(u0, u1) - mu_u)[None, :]
    dv = (np.arange(v0, v1) - mu_v)[:, None]
    maha = inv[0, 0] * du**2 + 2.0 * inv[0, 1] * du * dv + inv[1, 1] * dv**2
    window = np.exp(-0.5 * (maha - maha.min()))  # the grid's maximum is exactly 1
    out = np.zeros((h, w), dtype=np.float32)
    out[v0:v1, u0:u1] = window
    pv, pu = np.unravel_index(int(np.argmax(window)), window.shape)
    return out, (u0 + int(pu), v0 + int(pv))


def is_symmetric(inst: NocsInstance) -> bool:
    """Whether the instance's rotation is defined only up to a rotation about its y axis."""
    if ID_TO_CATEGORY[inst.class_id].symmetric:
        return True
    return inst.class_id == _MUG_ID and inst.handle_visible is False


def canonical_symmetric_rotation(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """The canonical ``R @ Ry(phi)`` of a symmetric object (rule in the module docstring).

    Args:
        rotation: (3, 3) canonical -> camera rotation.
        translation: (3,) the object's position in the camera frame (m).

    Returns:
        (3, 3) float64 rotation with the same y column whose z column is the unit projection of
        the direction to the camera, ``-t``, onto the plane normal to y.
    """
    R = np.asarray(rotation, dtype=np.float64)
    y = R[:, 1] / np.linalg.norm(R[:, 1])
    toward = -np.asarray(translation, dtype=np.float64)
    for candidate in (toward, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])):
        norm = np.linalg.norm(candidate)
        if norm == 0:
            continue
        p = candidate / norm
        p = p - (p @ y) * y
        if np.linalg.norm(p) > 1e-6:
            break
    z = p / np.linalg.norm(p)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)
