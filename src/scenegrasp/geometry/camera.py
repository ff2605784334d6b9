"""A pinhole camera with a look-at pose, per-pixel rays, projection and back-projection, and
:func:`backproject` for pixels given as arrays.

Conventions (OpenCV, shared with the scene renderer):

* camera frame: ``x`` right, ``y`` down, ``z`` forward (the optical axis);
* pixel ``(u, v)``: ``u`` is the column, ``v`` the row; integer coordinates are pixel *centres*,
  so an image of width ``W`` spans ``u`` in ``[-0.5, W - 0.5]`` and its centre is ``(W - 1) / 2``;
* ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` maps a camera-frame point ``(x, y, z)`` to
  ``(fx x / z + cx, fy y / z + cy)``;
* ``depth`` is the z-depth (distance along the optical axis), as in an RGB-D depth image, not the
  distance along the ray;
* ``cam_to_world`` is a 4x4 rigid transform whose rotation columns are the camera's x, y, z axes
  in world coordinates and whose translation is the camera centre (the eye).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Camera", "Intrinsics", "backproject", "look_at_pose", "orbit_camera"]


def _as_size(image_size: int | tuple[int, int]) -> tuple[int, int]:
    """``int`` or ``(width, height)`` -> ``(width, height)``, validated."""
    if isinstance(image_size, (int, np.integer)):
        w = h = int(image_size)
    else:
        if len(image_size) != 2:
            raise ValueError(f"image_size must be an int or (width, height), got {image_size!r}")
        w, h = (int(s) for s in image_size)
    if w <= 0 or h <= 0:
        raise ValueError(f"image size must be positive, got width={w}, height={h}")
    return w, h


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a ``width`` x ``height`` image (focal lengths and principal point in px)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")

    @classmethod
    def from_fov(cls, image_size: int | tuple[int, int], fov_deg: float) -> Intrinsics:
        """Square pixels, principal point at the image centre, ``fov_deg`` across the *smaller* side.

        Args:
            image_size: ``int`` (square) or ``(width, height)`` in pixels.
            fov_deg: full field of view in degrees, in (0, 180).
        """
        w, h = _as_size(image_size)
        if not 0.0 < fov_deg < 180.0:
            raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
        f = 0.5 * min(w, h) / np.tan(np.radians(fov_deg) / 2.0)
        return cls(fx=f, fy=f, cx=(w - 1) / 2.0, cy=(h - 1) / 2.0, width=w, height=h)

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> Intrinsics:
        """From a (3, 3) OpenCV camera matrix (skew must be zero)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3), got {K.shape}")
        if abs(K[0, 1]) > 1e-12:
            raise ValueError(f"skewed intrinsics are not supported (K[0,1] = {K[0, 1]})")
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) OpenCV camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the shape of an image made with these intrinsics."""
        return self.height, self.width


def look_at_pose(
    eye: np.ndarray, target: np.ndarray, up: ArrayLike = (0.0, 1.0, 0.0)
) -> np.ndarray:
    """(4, 4) ``cam_to_world`` of a camera at ``eye`` looking at ``target``.

    The image's "up" (``-y`` of the camera) is ``up`` projected onto the image plane. If the view
    direction is (nearly) parallel to ``up``, another world axis is used as ``up`` instead.

    Args:
        eye, target, up: (3,) world-frame points / vector.
    """
    eye = np.asarray(eye, dtype=np.float64).reshape(3)
    target = np.asarray(target, dtype=np.float64).reshape(3)
    up = np.asarray(up, dtype=np.float64).reshape(3)
    z = target - eye
    zn = np.linalg.norm(z)
    if zn < 1e-12:
        raise ValueError("eye and target coincide; the view direction is undefined")
    z /= zn
    if np.linalg.norm(up) < 1e-12:
        raise ValueError("up vector has zero length")
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6 * np.linalg.norm(up):
        # Looking straight along up: pick the world axis least aligned with the view.
        alt = np.eye(3)[int(np.argmin(np.abs(z)))]
        x = np.cross(z, alt)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # camera y points down in the image
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics plus a rigid ``cam_to_world`` pose (OpenCV axes, see the module doc)."""

    intrinsics: Intrinsics
    cam_to_world: np.ndarray  # (4, 4)

    def __post_init__(self) -> None:
        pose = np.asarray(self.cam_to_world, dtype=np.float64)
        if pose.shape != (4, 4):
            raise ValueError(f"cam_to_world must have shape (4, 4), got {pose.shape}")
        R = pose[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("cam_to_world rotation must be orthonormal and right-handed")
        object.__setattr__(self, "cam_to_world", pose)

    @classmethod
    def look_at(
        cls,
        eye: np.ndarray,
        target: np.ndarray,
        intrinsics: Intrinsics,
        up: ArrayLike = (0.0, 1.0, 0.0),
    ) -> Camera:
        """A camera at ``eye`` looking at ``target`` with world ``up`` pointing up in the image."""
        return cls(intrinsics, look_at_pose(eye, target, up))

    # ------------------------------------------------------------------ frames
    @property
    def position(self) -> np.ndarray:
        """(3,) camera centre in world coordinates."""
        return self.cam_to_world[:3, 3].copy()

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) camera-to-world rotation; columns are the camera x (right), y (down), z (forward)."""
        return self.cam_to_world[:3, :3].copy()

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit optical axis in world coordinates."""
        return self.cam_to_world[:3, 2].copy()

    @property
    def world_to_cam(self) -> np.ndarray:
        """(4, 4) inverse of ``cam_to_world``."""
        R = self.cam_to_world[:3, :3]
        out = np.eye(4)
        out[:3, :3] = R.T
        out[:3, 3] = -R.T @ self.cam_to_world[:3, 3]
        return out

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points."""
        p = np.asarray(points, dtype=np.float64)
        R = self.cam_to_world[:3, :3]
        return (p - self.cam_to_world[:3, 3]) @ R

    def camera_to_world(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points -> (..., 3) world points."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.cam_to_world[:3, :3].T + self.cam_to_world[:3, 3]

    # ------------------------------------------------------- pixels <-> points
    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points into the image.

        Args:
            points: (..., 3) world coordinates.
        Returns:
            ``(uv, depth)``: (..., 2) pixel coordinates (column, row) and (...,) z-depth. Points
            at or behind the camera plane (``depth <= 0``) get NaN pixel coordinates.
        """
        pc = self.world_to_camera(points)
        z = pc[..., 2]
        k = self.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            safe = np.where(z > 0, z, np.nan)
            u = k.fx * pc[..., 0] / safe + k.cx
            v = k.fy * pc[..., 1] / safe + k.cy
        return np.stack([u, v], axis=-1), z

    def pixel_directions(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixel coordinates -> (..., 3) unnormalised camera-frame rays with ``z = 1``."""
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape[-1] != 2:
            raise ValueError(f"uv must have shape (..., 2), got {uv.shape}")
        k = self.intrinsics
        x = (uv[..., 0] - k.cx) / k.fx
        y = (uv[..., 1] - k.cy) / k.fy
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def backproject(self, uv: np.ndarray, depth: np.ndarray | float) -> np.ndarray:
        """Lift pixels with z-depth to world points.

        Args:
            uv: (..., 2) pixel coordinates; depth: (...,) or scalar z-depth.
        Returns:
            (..., 3) world points.
        """
        d = self.pixel_directions(uv)
        depth = np.asarray(depth, dtype=np.float64)
        return self.camera_to_world(d * depth[..., None])

    def pixel_grid(self) -> np.ndarray:
        """(H, W, 2) coordinates ``(u, v)`` of every pixel centre."""
        k = self.intrinsics
        v, u = np.mgrid[0 : k.height, 0 : k.width].astype(np.float64)
        return np.stack([u, v], axis=-1)

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """One ray per pixel centre, row-major (pixel ``(u, v)`` is ray ``v * W + u``).

        Returns:
            ``(origins, directions)``: (H*W, 3) world-frame origins (all the camera centre) and
            (H*W, 3) unit directions.
        """
        d_cam = self.pixel_directions(self.pixel_grid()).reshape(-1, 3)
        d = d_cam @ self.cam_to_world[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        origins = np.broadcast_to(self.cam_to_world[:3, 3], d.shape).copy()
        return origins, d


def orbit_camera(
    target: np.ndarray,
    distance: float,
    azimuth_deg: float,
    elevation_deg: float,
    intrinsics: Intrinsics,
    up: ArrayLike = (0.0, 1.0, 0.0),
) -> Camera:
    """A camera on a sphere around ``target``, looking at it, for a ``y``-up world.

    Azimuth 0 / elevation 0 puts the eye on ``+z`` of ``target`` (looking along ``-z``, world
    ``+x`` to the right of the image); azimuth turns about ``+y`` (counter-clockwise seen from
    above), elevation raises the eye towards ``+y``.
    """
    if not distance > 0:
        raise ValueError(f"distance must be positive, got {distance}")
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    offset = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    target = np.asarray(target, dtype=np.float64).reshape(3)
    return Camera.look_at(target + distance * offset, target, intrinsics, up)


def backproject(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(M, 3) float64 camera-frame points ``z K^-1 [u, v, 1]`` of (M,) pixels with z-depth ``z``
    through the (3, 3) zero-skew ``K``."""
    z = np.asarray(z, dtype=np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack((x, y, z), axis=1)
