"""Recover an instance's pose and scale from its NOCS map and the depth (Umeyama + RANSAC).

NOCS CAMERA ships no pose labels and the REAL base download none either: the pose is the
similarity that maps the NOCS map's canonical coordinates onto the back-projected depth,

    p_cam ~= t + R @ (s * p_canonical)        (p_canonical in [-0.5, 0.5]^3, unit diagonal)

so, because canonical coordinates are unit-diagonal, the fitted ``s`` *is* the metric scale (the
bounding-box diagonal in metres). For REAL the scale is known (the norm of the model's bbox
dimensions) and can be held fixed (``known_scale``).

Points: for an instance, every pixel with ``mask == inst_id``, a finite coord and ``depth > 0``
is back-projected with the frame's pinhole K (OpenCV: pixel centres at integer coordinates,
``u`` = column, ``v`` = row, ``[x, y, z] = z * K^-1 [u, v, 1]``, i.e. ``x = (u - cx) z / fx``
without skew).

Fit: RANSAC over minimal samples of 4 correspondences (3 suffice for a similarity; the fourth
makes a degenerate or outlier-contaminated sample less likely to win), scored with MSAC
(truncated squared residuals, metres), then refit with :func:`umeyama` on the inliers until
the inlier set stops changing.

Symmetric categories (bottle, bowl, can, mugs without a visible handle) need no special handling
here: the NOCS map itself fixes the rotation about the symmetry axis (NOCS and our renderer
write the canonical coordinates of the model as posed), so the fit recovers the rotation that
produced the map. Which rotations count as equivalent is decided in evaluation, not here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenegrasp.config import ScenegraspError
from scenegrasp.nocs.frame import NocsFrame

__all__ = [
    "MIN_SAMPLE",
    "PoseFit",
    "PoseRecoveryError",
    "coord_extent_size",
    "instance_points",
    "recover_instance_pose",
    "recover_pose",
    "umeyama",
]

#: Correspondences per RANSAC hypothesis.
MIN_SAMPLE = 4

# A point set whose second singular value (after centring) is below this fraction of the first
# is treated as collinear: its rotation about the line is undetermined.
_DEGENERATE_RATIO = 1e-6


class PoseRecoveryError(ScenegraspError, ValueError):
    """The pose cannot be recovered: too few or degenerate points, or no consistent fit."""


@dataclass
class PoseFit:
    """A recovered similarity ``p_cam = translation + rotation @ (scale * p_canonical)``.

    Attributes:
        rotation: (3, 3) float64, orthonormal, det +1.
        translation: (3,) float64, metres.
        scale: bounding-box diagonal in metres (> 0).
        inliers: (N,) bool over the input correspondences.
        rmse: root-mean-square residual over the inliers, metres.
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    inliers: np.ndarray
    rmse: float

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    @property
    def inlier_ratio(self) -> float:
        return self.num_inliers / max(len(self.inliers), 1)


def _check_pairs(src: np.ndarray, dst: np.ndarray, min_points: int) -> tuple[np.ndarray, ...]:
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or src.shape != dst.shape:
        raise PoseRecoveryError(
            f"expected two (N, 3) point arrays of the same shape, got {src.shape} and {dst.shape}"
        )
    if len(src) < min_points:
        raise PoseRecoveryError(f"need at least {min_points} point pairs, got {len(src)}")
    if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise PoseRecoveryError("point arrays contain NaN or infinite values")
    return src, dst


def _fit_batch(
    src: np.ndarray, dst: np.ndarray, with_scale: bool, fixed_scale: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Umeyama on a batch of point sets.

    Args:
        src, dst: (B, n, 3).
        with_scale: estimate the scale (else 1, or ``fixed_scale`` when given).
        fixed_scale: a known scale; overrides ``with_scale``.

    Returns:
        s (B,), R (B, 3, 3), t (B, 3), valid (B,) bool (False: collinear src or scale <= 0).
    """
    mu_s, mu_d = src.mean(axis=1), dst.mean(axis=1)
    sc, dc = src - mu_s[:, None], dst - mu_d[:, None]
    sigma = np.einsum("bni,bnj->bij", dc, sc) / src.shape[1]
    U, D, Vt = np.linalg.svd(sigma)
    # Umeyama 1991, eq. 39-43: flip the weakest axis when U V^T would be a reflection.
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    d[d == 0] = 1.0
    S = np.ones((len(src), 3))
    S[:, 2] = d
    R = U @ (S[:, :, None] * Vt)
    if fixed_scale is not None:
        s = np.full(len(src), float(fixed_scale))
    elif with_scale:
        var_s = np.einsum("bni,bni->b", sc, sc) / src.shape[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.einsum("bi,bi->b", D, S) / var_s
    else:
        s = np.ones(len(src))
    t = mu_d - s[:, None] * np.einsum("bij,bj->bi", R, mu_s)
    sv = np.linalg.svd(sc, compute_uv=False)
    valid = (sv[:, 1] > _DEGENERATE_RATIO * sv[:, 0]) & (sv[:, 0] > 0)
    valid &= np.isfinite(s) & (s > 0)
    return s, R, t, valid


def umeyama(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ~= s * R @ src + t`` (Umeyama 1991).

    ``R`` is always a proper rotation (det +1): when the best orthogonal map is a reflection,
    the axis of the smallest singular value is flipped, as in Umeyama's paper.

    Args:
        src: (N, 3), N >= 3, not all collinear.
        dst: (N, 3).
        with_scale: estimate ``s``; otherwise ``s = 1`` (a rigid fit).

    Returns:
        (s, R (3, 3), t (3,)).

    Raises:
        PoseRecoveryError: bad shapes, fewer than 3 points, non-finite values, collinear or
            coincident ``src``, or a non-positive scale (``dst`` collapsed to a point).
    """
    src, dst = _check_pairs(src, dst, 3)
    s, R, t, valid = _fit_batch(src[None], dst[None], with_scale, None)
    if not valid[0]:
        raise PoseRecoveryError(
            f"degenerate point set ({len(src)} points): the source points are collinear or "
            "coincident, or the target points collapse to one point"
        )
    return float(s[0]), R[0], t[0]


def _residuals(
    s: np.ndarray, R: np.ndarray, t: np.ndarray, src: np.ndarray, dst: np.ndarray
) -> np.ndarray:
    """(B, N) distances between ``dst`` and each hypothesis' ``s R src + t``."""
    pred = s[:, None, None] * np.einsum("bij,nj->bni", R, src) + t[:, None, :]
    return np.linalg.norm(pred - dst[None], axis=2)


def _best_hypothesis(
    src: np.ndarray,
    dst: np.ndarray,
    rng: np.random.Generator,
    iterations: int,
    threshold: float,
    known_scale: float | None,
    max_scored: int,
    chunk: int = 32,
) -> tuple[float, np.ndarray, np.ndarray] | None:
    n = len(src)
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    best_cost = np.inf
    # Drawn with replacement: a repeated index only lowers the sample's rank, which the
    # degeneracy test catches; choice() without replacement would permute all N points per draw.
    samples = rng.integers(0, n, size=(iterations, MIN_SAMPLE))
    # Hypotheses are scored on a random subset (an instance can cover 10^5 pixels); the refit
    # on all inliers afterwards restores the full accuracy.
    scored = rng.choice(n, size=max_scored, replace=False) if n > max_scored else slice(None)
    src_scored, dst_scored = src[scored], dst[scored]
    for start in range(0, iterations, chunk):
        idx = samples[start : start + chunk]
        s, R, t, valid = _fit_batch(src[idx], dst[idx], True, known_scale)
        if not np.any(valid):
            continue
        s, R, t = s[valid], R[valid], t[valid]
        err = _residuals(s, R, t, src_scored, dst_scored)
        cost = np.minimum(err, threshold) ** 2  # MSAC
        total = cost.sum(axis=1)
        k = int(np.argmin(total))
        if total[k] < best_cost:
            best_cost = float(total[k])
            best = (float(s[k]), R[k], t[k])
    return best


def recover_pose(
    coord_points: np.ndarray,
    cam_points: np.ndarray,
    *,
    rng: np.random.Generator,
    iterations: int = 200,
    inlier_threshold_m: float = 0.01,
    known_scale: float | None = None,
    max_refits: int = 10,
    max_scored_points: int = 2000,
) -> PoseFit:
    """Robustly fit ``cam ~= t + R @ (s * coord)`` with RANSAC and refit on the inliers.

    Args:
        coord_points: (N, 3) canonical coordinates (unit-diagonal NOCS units).
        cam_points: (N, 3) camera-frame points, metres.
        rng: random generator for the minimal samples (the result is deterministic given it).
        iterations: number of minimal-sample hypotheses.
        inlier_threshold_m: a correspondence is an inlier when its residual is below this.
        known_scale: hold the scale fixed (e.g. REAL's bbox norm) instead of estimating it.
        max_refits: at most this many refit/re-classify rounds after RANSAC.
        max_scored_points: hypotheses are scored on a random subset of at most this many
            correspondences (speed); inliers and the refit always use all of them.

    Returns:
        the :class:`PoseFit` of the final refit.

    Raises:
        PoseRecoveryError: fewer than :data:`MIN_SAMPLE` points, every sample degenerate (e.g.
            collinear points), or fewer than :data:`MIN_SAMPLE` inliers.
    """
    src, dst = _check_pairs(coord_points, cam_points, MIN_SAMPLE)
    if iterations < 1 or not inlier_threshold_m > 0:
        raise ValueError(
            f"iterations must be >= 1 and inlier_threshold_m > 0, got {iterations}, "
            f"{inlier_threshold_m}"
        )
    if known_scale is not None and not (np.isfinite(known_scale) and known_scale > 0):
        raise ValueError(f"known_scale must be a positive number, got {known_scale}")
    best = _best_hypothesis(
        src, dst, rng, iterations, inlier_threshold_m, known_scale, max_scored_points
    )
    if best is None:
        raise PoseRecoveryError(
            f"all {iterations} RANSAC samples of {len(src)} points were degenerate "
            "(the canonical coordinates are collinear or coincident)"
        )
    s, R, t = best
    inliers = _residuals(np.array([s]), R[None], t[None], src, dst)[0] < inlier_threshold_m
    for _ in range(max_refits):
        if np.count_nonzero(inliers) < MIN_SAMPLE:
            raise PoseRecoveryError(
                f"only {np.count_nonzero(inliers)} of {len(src)} points are inliers "
                f"(threshold {inlier_threshold_m} m); need at least {MIN_SAMPLE}"
            )
        s_b, R_b, t_b, valid = _fit_batch(src[inliers][None], dst[inliers][None], True, known_scale)
        if not valid[0]:
            break  # keep the previous (valid) estimate
        s, R, t = float(s_b[0]), R_b[0], t_b[0]
        new = _residuals(np.array([s]), R[None], t[None], src, dst)[0] < inlier_threshold_m
        if np.array_equal(new, inliers):
            break
        inliers = new
    if np.count_nonzero(inliers) < MIN_SAMPLE:
        raise PoseRecoveryError(
            f"only {np.count_nonzero(inliers)} of {len(src)} points are inliers after refitting"
        )
    err = _residuals(np.array([s]), R[None], t[None], src, dst)[0]
    rmse = float(np.sqrt(np.mean(err[inliers] ** 2)))
    return PoseFit(rotation=R, translation=t, scale=s, inliers=inliers, rmse=rmse)


def instance_points(
    frame: NocsFrame, inst_id: int, min_pixels: int = 10
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The correspondences of one instance: canonical coords, camera points and their pixels.

    Uses the pixels with ``mask == inst_id``, a finite coord and ``depth > 0``.

    Returns:
        coord (N, 3) float64, camera points (N, 3) float64 metres, pixels (N, 2) int (row, col).

    Raises:
        PoseRecoveryError: the frame has no NOCS map, or fewer than ``min_pixels`` valid pixels
            (the message names the frame and the instance).
    """
    where = f"frame {frame.frame_id or '(unnamed)'}, instance {inst_id}"
    if frame.coord is None:
        raise PoseRecoveryError(f"{where}: the frame has no NOCS map (coord), cannot recover")
    valid = (frame.mask == inst_id) & (frame.depth > 0) & np.all(np.isfinite(frame.coord), axis=2)
    rows, cols = np.nonzero(valid)
    if len(rows) < min_pixels:
        raise PoseRecoveryError(
            f"{where}: only {len(rows)} pixels with mask, finite NOCS coordinates and depth "
            f"(need at least {min_pixels}); the object may be occluded or outside the image"
        )
    z = frame.depth[rows, cols].astype(np.float64)
    uv1 = np.stack([cols, rows, np.ones_like(rows)], axis=1).astype(np.float64)
    rays = uv1 @ np.linalg.inv(frame.intrinsics).T
    cam = rays / rays[:, 2:3] * z[:, None]
    coord = frame.coord[rows, cols].astype(np.float64)
    return coord, cam, np.stack([rows, cols], axis=1)


def coord_extent_size(coord_points: np.ndarray) -> np.ndarray:
    """Canonical box extents estimated from visible coords: ``2 * max |coord|`` per axis.

    A lower bound of the true ``size`` (only the visible surface is seen); used when no mesh is
    available. Args: coord_points (N, 3). Returns (3,), each at least 1e-6.
    """
    pts = np.asarray(coord_points, dtype=np.float64)
    return np.maximum(2.0 * np.max(np.abs(pts), axis=0), 1e-6)


def recover_instance_pose(
    frame: NocsFrame,
    inst_id: int,
    rng: np.random.Generator | None = None,
    *,
    iterations: int = 200,
    inlier_threshold_m: float = 0.01,
    known_scale: float | None = None,
    min_pixels: int = 10,
) -> PoseFit:
    """Recover one instance's pose from the frame's NOCS map and depth.

    Args:
        frame: the frame (depth in metres, NOCS map, intrinsics).
        inst_id: the instance's mask id.
        rng: generator for RANSAC; ``None`` uses a fixed seed (0) so results are reproducible.
        iterations, inlier_threshold_m, known_scale: see :func:`recover_pose`.
        min_pixels: fewer valid pixels than this is an error.

    Raises:
        PoseRecoveryError: see :func:`instance_points` and :func:`recover_pose`; messages name
            the frame and the instance.
    """
    coord, cam, _ = instance_points(frame, inst_id, min_pixels)
    try:
        return recover_pose(
            coord,
            cam,
            rng=rng if rng is not None else np.random.default_rng(0),
            iterations=iterations,
            inlier_threshold_m=inlier_threshold_m,
            known_scale=known_scale,
        )
    except PoseRecoveryError as exc:
        raise PoseRecoveryError(
            f"frame {frame.frame_id or '(unnamed)'}, instance {inst_id}: {exc}"
        ) from exc
