"""Rotation helpers shared by evaluation, refinement and diagnostics: the NOCS rotation error
(symmetric about y or geodesic) and rotations about the y axis."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["rot_y", "rotation_error_deg", "translation_error_cm"]


def rot_y(theta: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about y by ``theta`` (radians), NOCS's ``y_rotation_matrix``."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros((*np.shape(theta), 3, 3))
    out[..., 0, 0], out[..., 0, 2], out[..., 1, 1] = c, s, 1.0
    out[..., 2, 0], out[..., 2, 2] = -s, c
    return out


def rotation_error_deg(R_pred: np.ndarray, R_gt: np.ndarray, symmetric: Any = False) -> np.ndarray:
    """Rotation error in degrees, (...,) for (..., 3, 3) pairs (broadcast).

    Symmetric (bool or (...,) bool): the angle between the y axes (``R[:, 1]``); else the
    geodesic angle of ``R_pred R_gt^T``. ``atan2`` forms, accurate at 0 and 180 degrees.
    """
    Rp, Rg = np.asarray(R_pred, np.float64), np.asarray(R_gt, np.float64)
    yp, yg = Rp[..., :, 1], Rg[..., :, 1]
    sym_angle = np.arctan2(np.linalg.norm(np.cross(yp, yg), axis=-1), (yp * yg).sum(-1))
    rel = Rp @ np.swapaxes(Rg, -1, -2)
    axis = np.stack(
        [rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0], rel[..., 1, 0] - rel[..., 0, 1]],
        axis=-1,
    )  # fmt: skip
    trace = rel[..., 0, 0] + rel[..., 1, 1] + rel[..., 2, 2]
    geo = np.arctan2(0.5 * np.linalg.norm(axis, axis=-1), 0.5 * (trace - 1.0))
    return np.rad2deg(np.where(np.asarray(symmetric, bool), sym_angle, geo))


def translation_error_cm(t_pred: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """``100 * |t_pred - t_gt|`` (...,) cm for (..., 3) metre translations (broadcast)."""
    return 100.0 * np.linalg.norm(np.asarray(t_pred, float) - np.asarray(t_gt, float), axis=-1)
