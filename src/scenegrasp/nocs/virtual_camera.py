"""Resampling an RGB-D frame into a *virtual camera*: another pinhole K and image size that share
the original camera's optical centre and axes.

A virtual pixel ``(u', v')`` takes the original pixel ``u = cx + (u' - cx') fx / fx'``,
``v = cy + (v' - cy') fy / fy'``: a scale by ``f / f'`` and a crop or zero pad. Both cameras see
the same ray through corresponding pixels, and depth is z-depth along the shared optical axis, so
depth values, poses and every 3D target are unchanged; only pixel quantities move. Colour is
bilinear (a 2x decimation with ``cx = (W - 1) / 2`` samples the centre of each 2x2 block, i.e.
averages it); depth, masks and NOCS maps are nearest, so no value is ever blended across an
object edge. Pixels outside the original image are 0 (no depth), background in the mask, NaN in
the NOCS map.

The predictor (:mod:`scenegrasp.inference.predictor`) brings a user's image into the network's
training camera with the same map; :class:`ResampledFrames` does it for training frames, so a
network can train on a smaller virtual camera (``data.camera``) than the data was rendered with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any, Protocol

import cv2
import numpy as np

from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame
from scenegrasp.nocs.io import intrinsics_problem

__all__ = [
    "ResampledFrames",
    "camera_matrix",
    "resample_frame",
    "virtual_to_original",
    "warp_to_virtual",
]

_CAMERA_KEYS = ("fx", "fy", "cx", "cy", "width", "height")


def camera_matrix(camera: Mapping[str, Any], where: str = "camera") -> tuple[np.ndarray, int, int]:
    """``{fx, fy, cx, cy, width, height}`` -> ((3, 3) K float64, height, width).

    Raises:
        ValueError: a key missing or unknown, a non-positive size, or intrinsics that are not a
            pinhole camera with its principal point inside the image.
    """
    keys = set(camera)
    if keys != set(_CAMERA_KEYS):
        missing, unknown = sorted(set(_CAMERA_KEYS) - keys), sorted(keys - set(_CAMERA_KEYS))
        raise ValueError(
            f"{where} must have exactly the keys {list(_CAMERA_KEYS)} "
            f"(missing {missing}, unknown {unknown})"
        )
    height, width = int(camera["height"]), int(camera["width"])
    if height < 1 or width < 1 or height != camera["height"] or width != camera["width"]:
        raise ValueError(f"{where}: width and height must be positive ints, got {width}x{height}")
    fx, fy, cx, cy = (float(camera[k]) for k in ("fx", "fy", "cx", "cy"))
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    problem = intrinsics_problem(K, (height, width), where)
    if problem is not None:
        raise ValueError(problem)
    return K, height, width


def virtual_to_original(K: np.ndarray, K_virtual: np.ndarray) -> np.ndarray:
    """(2, 3) affine map of virtual pixels ``(u', v', 1)`` to original pixels ``(u, v)``."""
    sx, sy = K[0, 0] / K_virtual[0, 0], K[1, 1] / K_virtual[1, 1]
    return np.array(
        [[sx, 0.0, K[0, 2] - sx * K_virtual[0, 2]], [0.0, sy, K[1, 2] - sy * K_virtual[1, 2]]],
        dtype=np.float64,
    )


def warp_to_virtual(image: np.ndarray, to_original: np.ndarray, size: tuple[int, int],
                    linear: bool, fill: float) -> np.ndarray:  # fmt: skip
    """``image`` (H, W[, C]) sampled at the virtual pixels of a ``size = (width, height)``
    image (``to_original``: :func:`virtual_to_original`); bilinear or nearest, ``fill`` outside."""
    interpolation = cv2.INTER_LINEAR if linear else cv2.INTER_NEAREST
    return cv2.warpAffine(image, to_original, size, flags=interpolation | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(fill,) * 4)  # fmt: skip


def resample_frame(frame: NocsFrame, K_virtual: np.ndarray, height: int, width: int) -> NocsFrame:
    """The frame as the virtual camera ``K_virtual`` with a ``height x width`` image sees it.

    Instances keep their poses (they are 3D); an instance whose pixels all fall outside the
    virtual image is kept too, with no pixels (the targets skip it, as any unseen instance).
    """
    K = np.asarray(frame.intrinsics, dtype=np.float64)
    to_original = virtual_to_original(K, np.asarray(K_virtual, dtype=np.float64))
    if (height, width) == frame.depth.shape and np.allclose(to_original, np.eye(2, 3)):
        return frame
    size = (int(width), int(height))
    color = warp_to_virtual(frame.color, to_original, size, linear=True, fill=0)
    depth = warp_to_virtual(frame.depth, to_original, size, linear=False, fill=0)
    mask = warp_to_virtual(frame.mask, to_original, size, linear=False, fill=BACKGROUND_ID)
    coord = None
    if frame.coord is not None:
        coord = warp_to_virtual(frame.coord, to_original, size, linear=False, fill=float("nan"))
    clean = None
    if frame.depth_clean is not None:
        clean = warp_to_virtual(frame.depth_clean, to_original, size, linear=False, fill=0)
    return replace(frame, color=color, depth=depth, mask=mask, coord=coord, depth_clean=clean,
                   intrinsics=np.array(K_virtual, dtype=np.float64))  # fmt: skip


class _Frames(Protocol):
    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> NocsFrame: ...


class ResampledFrames:
    """A frame source whose frames are resampled into one virtual camera on reading.

    Args:
        frames: the original frames (anything with ``len`` and integer indexing).
        camera: ``{fx, fy, cx, cy, width, height}`` of the virtual camera.
    """

    def __init__(self, frames: _Frames, camera: Mapping[str, Any]) -> None:
        self.frames = frames
        self.K, self.height, self.width = camera_matrix(camera, "data.camera")

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> NocsFrame:
        return resample_frame(self.frames[index], self.K, self.height, self.width)

    def __repr__(self) -> str:
        return f"ResampledFrames({self.frames!r}, {self.width}x{self.height})"
