"""2-D profiles of the procedural families: arcs, offsets, fillets, resampling, and their checks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

_AXIS_EPS = 1e-12


def arc(center: ArrayLike, radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """Points on a circular arc from angle ``a0`` to ``a1`` (radians, inclusive), shape (n, 2)."""
    if n < 2:
        raise ValueError(f"an arc needs at least 2 points, got {n}")
    t = np.linspace(a0, a1, n)
    c = np.asarray(center, dtype=np.float64)
    return np.column_stack([c[0] + radius * np.cos(t), c[1] + radius * np.sin(t)])


def polyline_length(points: np.ndarray) -> float:
    """Total length of a polyline of shape (N, D)."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """Resample a polyline (N, D) to ``n`` points evenly spaced by arc length, shape (n, D)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, d]) for d in range(points.shape[1])])


def offset_polyline(points: np.ndarray, distance: float) -> np.ndarray:
    """Offset an open 2D polyline (N, 2) by ``distance`` along its left normal, shape (M, 2).

    The left normal of direction (dx, dy) is (-dy, dx). Vertex normals average the adjacent
    segment normals (mitred), so the offset stays at ``distance`` from each segment; where the
    curve bends tighter than ``distance`` the loops this makes are cut out (:func:`untangle`),
    so M <= N points come back.
    """
    d = np.diff(points, axis=0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    seg_n = np.column_stack([-d[:, 1], d[:, 0]])
    vn = np.empty_like(points)
    vn[0], vn[-1] = seg_n[0], seg_n[-1]
    mid = seg_n[:-1] + seg_n[1:]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    # mitre: scale so that the offset is `distance` from both adjacent segments
    cos_half = np.sum(mid * seg_n[1:], axis=1, keepdims=True)
    vn[1:-1] = mid / np.clip(cos_half, 0.5, None)
    return untangle(points + distance * vn)


def untangle(points: np.ndarray) -> np.ndarray:
    """Cut the loops out of a self-intersecting open 2D polyline (N, 2), shape (M, 2).

    Offsetting a curve towards the inside of a bend tighter than the offset distance makes a
    small "swallowtail" loop; each loop is replaced by the crossing point of its two segments.
    """
    p = np.asarray(points, dtype=float)
    while len(p) >= 4:
        seg = np.stack([p[:-1], p[1:]], axis=1)
        hit = np.triu(_segments_cross(seg), k=2)
        if not hit.any():
            break
        i, j = np.argwhere(hit)[0]
        (a, b), (c, d) = seg[i], seg[j]
        den = (b[0] - a[0]) * (d[1] - c[1]) - (b[1] - a[1]) * (d[0] - c[0])
        if abs(den) < 1e-15:  # collinear overlap: drop the points in between
            x = p[i + 1]
        else:
            u = ((c[0] - a[0]) * (d[1] - c[1]) - (c[1] - a[1]) * (d[0] - c[0])) / den
            x = a + u * (b - a)
        p = np.vstack([p[: i + 1], x[None], p[j + 1 :]])
    return p


def fillet_polyline(points: np.ndarray, radii: Sequence[float], n_arc: int = 8) -> np.ndarray:
    """Round the interior corners of a 2D polyline (K, 2) with circular arcs.

    ``radii`` has one radius per interior corner (K - 2); 0 keeps the corner sharp. Each radius
    is reduced where needed so that fillets never overlap (each uses at most half of a shared
    segment, or all of an end segment); one that would leave only a sliver of straight segment
    is grown to use all of it, and one below 1e-4 of the outline's size is dropped, so no two
    output points nearly coincide. Returns shape (M, 2).
    """
    p = np.asarray(points, dtype=float)
    if len(radii) != len(p) - 2:
        raise ValueError(f"need {len(p) - 2} fillet radii for {len(p)} points, got {len(radii)}")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    size = float(np.ptp(p, axis=0).max())
    out = [p[0]]
    for k in range(1, len(p) - 1):
        u_in = (p[k] - p[k - 1]) / seg[k - 1]
        u_out = (p[k + 1] - p[k]) / seg[k]
        turn = np.arccos(np.clip(np.dot(u_in, u_out), -1.0, 1.0))
        if radii[k - 1] <= 0 or turn < 1e-6:
            out.append(p[k])
            continue
        avail_in = seg[k - 1] if k == 1 else seg[k - 1] / 2
        avail_out = seg[k] if k == len(p) - 2 else seg[k] / 2
        avail = min(avail_in, avail_out)
        tan_len = min(radii[k - 1] * np.tan(turn / 2), avail)
        if avail - tan_len < 0.05 * tan_len:
            # snap: a sliver of straight segment left between fillets gives nearly coincident
            # points, which later trouble swept tubes and booleans (float32 in manifold)
            tan_len = avail
        r = tan_len / np.tan(turn / 2)
        if r < 1e-4 * size:  # a fillet this small only adds nearly coincident points
            out.append(p[k])
            continue
        a = p[k] - u_in * tan_len
        b = p[k] + u_out * tan_len
        cross = u_in[0] * u_out[1] - u_in[1] * u_out[0]
        normal_in = np.array([-u_in[1], u_in[0]]) * np.sign(cross)
        c = a + normal_in * r
        a0 = np.arctan2(a[1] - c[1], a[0] - c[0])
        a1 = np.arctan2(b[1] - c[1], b[0] - c[0])
        da = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
        out.extend(arc(c, r, a0, a0 + da, n_arc))
    out.append(p[-1])
    res = np.asarray(out)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(res, axis=0), axis=1) > 1e-12])
    return res[keep]


def _segments_cross(s: np.ndarray) -> np.ndarray:
    """Pairwise proper-or-touching intersection of 2D segments s (S, 2, 2) -> bool (S, S)."""
    a, b = s[:, None, 0], s[:, None, 1]
    c, d = s[None, :, 0], s[None, :, 1]

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    def on_segment(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        # r lies within the bounding box of segment pq (used when p, q, r are collinear)
        return (
            (np.minimum(p[..., 0], q[..., 0]) - tol <= r[..., 0])
            & (r[..., 0] <= np.maximum(p[..., 0], q[..., 0]) + tol)
            & (np.minimum(p[..., 1], q[..., 1]) - tol <= r[..., 1])
            & (r[..., 1] <= np.maximum(p[..., 1], q[..., 1]) + tol)
        )

    scale = max(float(np.abs(s).max()), 1.0)
    tol = 1e-12 * scale
    eps = 1e-12 * scale * scale
    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)
    touch = (
        ((np.abs(o1) <= eps) & on_segment(a, b, c))
        | ((np.abs(o2) <= eps) & on_segment(a, b, d))
        | ((np.abs(o3) <= eps) & on_segment(c, d, a))
        | ((np.abs(o4) <= eps) & on_segment(c, d, b))
    )
    return proper | touch


def check_profile(profile: np.ndarray, closed: bool = False) -> None:
    """Raise ValueError unless ``profile`` (N, 2) is a simple (r, y) curve with r >= 0.

    Open profiles must start and end on the axis (r = 0) and stay off it in between.
    """
    p = np.asarray(profile, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ValueError(f"profile must have shape (N >= 3, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("profile has non-finite points")
    if np.any(p[:, 0] < -_AXIS_EPS):
        raise ValueError(f"profile has negative radius (min r = {p[:, 0].min():g})")
    if not closed:
        if abs(p[0, 0]) > _AXIS_EPS or abs(p[-1, 0]) > _AXIS_EPS:
            raise ValueError("an open profile must start and end on the axis (r = 0)")
        if np.any(p[1:-1, 0] <= _AXIS_EPS):
            raise ValueError("an open profile may touch the axis only at its two ends")
    elif np.any(p[:, 0] <= _AXIS_EPS):
        raise ValueError("a closed (ring) profile must not touch the axis")
    if np.any(np.linalg.norm(np.diff(p, axis=0), axis=1) <= 1e-12):
        raise ValueError("profile has repeated consecutive points")
    pts = np.vstack([p, p[:1]]) if closed else p
    seg = np.stack([pts[:-1], pts[1:]], axis=1)
    hit = _segments_cross(seg)
    n = len(seg)
    i, j = np.triu_indices(n, k=2)
    if closed:  # first and last segments share a vertex
        keep = ~((i == 0) & (j == n - 1))
        i, j = i[keep], j[keep]
    bad = hit[i, j]
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(f"profile self-intersects (segments {i[k]} and {j[k]})")
