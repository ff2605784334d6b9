"""Depth-sensor noise: turn a rendered (clean) z-depth image into a Kinect-like reading.

Conventions: ``depth`` is the z-depth in metres (float32, ``H x W``), ``0`` = no reading; normals
(optional) are camera-frame unit normals facing the camera, ``0`` where there is no surface, as
:func:`scenegrasp.scenes.render.render_scene` returns them; pixel centres are integer coordinates
(OpenCV camera axes, see :mod:`scenegrasp.geometry.camera`).

The model, applied in this order (every random draw comes from the caller's generator):

1. readings outside ``[min_range, max_range]`` become 0;
2. *grazing dropout*: pixels whose normal makes more than ``grazing_dropout_deg`` with the
   viewing ray return nothing (the IR pattern is too foreshortened to match);
3. *edge dropout*: pixels on a depth discontinuity (a 4-neighbour differs by more than
   ``edge_jump``, or has no reading) are dropped with probability ``edge_dropout``;
4. *random dropout*: a fraction ``random_dropout`` of the pixels is dropped uniformly;
5. *lateral noise*: each pixel takes the reading of the pixel nearest to its centre shifted by
   ``N(0, lateral_px^2)`` per axis, i.e. of the pixel ``round(N(0, lateral_px^2))`` away
   (nearest resampling: no interpolated "flying" depths; shift probabilities are quantised to
   2^-16, which makes the draw ~3x cheaper);
6. *axial noise*: ``z + N(0, sigma_z^2)`` with ``sigma_z = axial_base + axial_quad (z - axial_z0)^2``
   (the Kinect model of Nguyen, Izadi & Lovell 2012), then step 1 again (a reading pushed out of
   range, or to ``<= 0``, is no reading).

Pixels without a reading in the input stay without one. Quantisation (e.g. to millimetres) is
left to the file writer.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy import special

from scenegrasp.geometry.camera import Intrinsics

__all__ = ["DepthNoiseConfig", "apply_depth_noise"]


@dataclass
class DepthNoiseConfig:
    """Parameters of :func:`apply_depth_noise` (lengths in metres, angles in degrees).

    Attributes:
        enabled: if False, :func:`apply_depth_noise` returns an unchanged copy.
        axial_base, axial_quad, axial_z0: ``sigma_z = axial_base + axial_quad (z - axial_z0)^2``.
        lateral_px: standard deviation (pixels) of the per-pixel resampling offset, per axis.
        edge_dropout: probability to drop a pixel on a depth discontinuity.
        edge_jump: depth difference to a 4-neighbour that makes a discontinuity.
        grazing_dropout_deg: drop pixels whose normal is farther than this from the view ray
            (needs normals; 90 disables it).
        random_dropout: fraction of pixels dropped uniformly at random.
        max_range, min_range: readings outside ``[min_range, max_range]`` are 0.
    """

    enabled: bool = True
    axial_base: float = 0.0012
    axial_quad: float = 0.0019
    axial_z0: float = 0.4
    lateral_px: float = 0.5
    edge_dropout: float = 0.5
    edge_jump: float = 0.02
    grazing_dropout_deg: float = 80.0
    random_dropout: float = 0.002
    max_range: float = 4.0
    min_range: float = 0.2

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first invalid field."""
        for name in ("axial_base", "axial_quad", "axial_z0", "lateral_px", "edge_jump",
                     "grazing_dropout_deg", "edge_dropout", "random_dropout", "max_range",
                     "min_range"):  # fmt: skip
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"DepthNoiseConfig.{name} must be finite, got {value}")
        for name in ("axial_base", "axial_quad", "lateral_px"):
            if getattr(self, name) < 0:
                raise ValueError(
                    f"DepthNoiseConfig.{name} is a standard deviation and must be >= 0, "
                    f"got {getattr(self, name)}"
                )
        for name in ("edge_dropout", "random_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(
                    f"DepthNoiseConfig.{name} is a probability and must be in [0, 1], "
                    f"got {getattr(self, name)}"
                )
        if not self.edge_jump > 0:
            raise ValueError(f"DepthNoiseConfig.edge_jump must be > 0, got {self.edge_jump}")
        if not 0.0 < self.grazing_dropout_deg <= 90.0:
            raise ValueError(
                "DepthNoiseConfig.grazing_dropout_deg must be in (0, 90] (90 disables it), "
                f"got {self.grazing_dropout_deg}"
            )
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(
                "DepthNoiseConfig needs 0 <= min_range < max_range, got "
                f"min_range={self.min_range}, max_range={self.max_range}"
            )

    def axial_sigma(self, z: np.ndarray) -> np.ndarray:
        """(...,) z-depth (m) -> (...,) standard deviation (m) of the axial noise."""
        z = np.asarray(z)
        return self.axial_base + self.axial_quad * (z - self.axial_z0) ** 2


def _check_inputs(
    depth: np.ndarray, normals: np.ndarray | None, intrinsics: Intrinsics | None
) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image, got shape {d.shape}")
    d = d.astype(np.float32)
    if not np.all(np.isfinite(d)) or d.min(initial=0.0) < 0:
        raise ValueError("depth must be finite and >= 0 (0 = no reading)")
    if normals is not None and np.shape(normals) != (*d.shape, 3):
        raise ValueError(f"normals must have shape {(*d.shape, 3)}, got {np.shape(normals)}")
    if intrinsics is not None and intrinsics.shape != d.shape:
        raise ValueError(f"intrinsics are for {intrinsics.shape} images, the depth is {d.shape}")
    return d


@functools.lru_cache(maxsize=4)
def _unit_rays(intrinsics: Intrinsics) -> np.ndarray:
    """(3, H*W) float32 unit viewing rays of the pixel centres (x, y, z rows; pixels row-major;
    read-only, cached)."""
    k = intrinsics
    v, u = np.mgrid[0 : k.height, 0 : k.width].astype(np.float64)
    rays = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    out = np.ascontiguousarray(rays.reshape(-1, 3).T, dtype=np.float32)
    out.flags.writeable = False
    return out


def _dot(a: list[np.ndarray], b: list[np.ndarray] | np.ndarray) -> np.ndarray:
    """Row-wise dot product of 3 columns each, summed in the order of ``einsum("ij,ij->i")``
    (without its per-row overhead)."""
    out = a[0] * b[0]
    out += a[1] * b[1]
    out += a[2] * b[2]
    return out


def _grazing(
    normals: np.ndarray, intrinsics: Intrinsics | None, max_angle_deg: float
) -> np.ndarray:
    """(H, W) bool: the normal is farther than ``max_angle_deg`` from the (reversed) view ray.

    Without intrinsics every view ray is taken as the optical axis. Zero normals never count.
    """
    shape = normals.shape[:2]
    n = np.asarray(normals, dtype=np.float32).reshape(-1, 3)
    columns = [n[:, c] for c in range(3)]
    if intrinsics is None:
        cos = -columns[2]
    else:
        cos = -_dot(columns, _unit_rays(intrinsics))
    has_normal = _dot(columns, columns) > 0.25  # unit normals, or 0 for "none"
    limit = np.float32(np.cos(np.radians(max_angle_deg)))
    return (has_normal & (cos < limit)).reshape(shape)


def _discontinuities(d: np.ndarray, jump: float) -> np.ndarray:
    """(H, W) bool: pixels with a reading next to a 4-neighbour ``jump`` away or unread."""
    valid = d > 0
    edge = np.zeros(d.shape, dtype=bool)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(1, None), slice(None, -1)
        ta, tb = tuple(a), tuple(b)
        step = (np.abs(d[ta] - d[tb]) > jump) | (valid[ta] != valid[tb])
        edge[ta] |= step
        edge[tb] |= step
    return edge & valid


_SHIFT_LEVELS = 1 << 16


@functools.lru_cache(maxsize=16)
def _rounded_gaussian_lut(sigma_px: float) -> np.ndarray:
    """(2^16,) int32 table: entry ``i`` of a uniform 16-bit draw is a sample of
    ``round(N(0, sigma^2))``, with the probabilities quantised to 2^-16.

    Drawing 16-bit integers and looking them up costs about a third of drawing float Gaussians.
    """
    k_max = int(np.ceil(6.0 * sigma_px + 1.0))
    ks = np.arange(-k_max, k_max + 1)
    cdf = special.ndtr((ks + 0.5) / sigma_px)
    cdf[-1] = 1.0
    bounds = np.rint(cdf * _SHIFT_LEVELS).astype(np.int64)
    counts = np.diff(np.concatenate([[0], bounds]))
    lut = np.repeat(ks, counts).astype(np.int32)
    lut.flags.writeable = False
    return lut


def _lateral_resample(d: np.ndarray, rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    """Each pixel takes the value at its centre shifted by ``round(N(0, sigma^2))`` pixels per
    axis (nearest resampling, clamped at the image border)."""
    h, w = d.shape
    lut = _rounded_gaussian_lut(float(sigma_px))
    shift = lut[rng.integers(0, _SHIFT_LEVELS, size=(2, h, w), dtype=np.uint16)]
    rows = np.clip(shift[0] + np.arange(h, dtype=np.int32)[:, None], 0, h - 1)
    cols = np.clip(shift[1] + np.arange(w, dtype=np.int32)[None, :], 0, w - 1)
    return np.take(d.reshape(-1), rows * w + cols)  # flat gathers beat 2-D fancy indexing


def apply_depth_noise(
    depth: np.ndarray,
    rng: np.random.Generator,
    config: DepthNoiseConfig,
    normals: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
) -> np.ndarray:
    """A noisy sensor reading of a clean z-depth image (model in the module docstring).

    Args:
        depth: (H, W) clean z-depth in metres, finite, ``>= 0`` (0 = no reading).
        rng: the source of every random draw (same generator state -> same output).
        config: the noise parameters.
        normals: (H, W, 3) camera-frame unit normals facing the camera (0 where no surface),
            for the grazing-angle dropout; without them that step is skipped.
        intrinsics: the image's intrinsics, for the per-pixel viewing rays of the grazing test;
            without them every ray is taken as the optical axis.
    Returns:
        (H, W) float32 new array: finite, ``>= 0``, 0 wherever ``depth`` is 0.
    """
    d = _check_inputs(depth, normals, intrinsics)
    if not config.enabled:
        return d  # already a copy
    config.validate()
    unread = d <= 0
    # np.copyto(where=) is ~5x faster than boolean-mask assignment
    np.copyto(d, 0.0, where=(d < config.min_range) | (d > config.max_range))

    drop = np.zeros(d.shape, dtype=bool)
    if normals is not None and config.grazing_dropout_deg < 90.0:
        drop |= _grazing(normals, intrinsics, config.grazing_dropout_deg)
    if config.edge_dropout > 0:
        edge = np.flatnonzero(_discontinuities(d, config.edge_jump))
        hit = edge[rng.random(len(edge), dtype=np.float32) < config.edge_dropout]
        drop.reshape(-1)[hit] = True
    if config.random_dropout > 0:
        drop |= rng.random(d.shape, dtype=np.float32) < config.random_dropout
    np.copyto(d, 0.0, where=drop)

    if config.lateral_px > 0:
        d = _lateral_resample(d, rng, config.lateral_px)
    read = d > 0
    sigma = config.axial_sigma(d).astype(np.float32)
    noisy = d + sigma * rng.standard_normal(d.shape, dtype=np.float32)
    out_of_range = (noisy < config.min_range) | (noisy > config.max_range)
    np.copyto(noisy, 0.0, where=~read | unread | out_of_range | (noisy <= 0))
    return noisy
