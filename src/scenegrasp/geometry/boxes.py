"""Oriented 3D boxes: corners and the exact (or the public NOCS code's legacy) 3D IoU.

Boxes
    An object's box is the oriented box of extents ``scale * size`` (metres), centred at ``t``,
    axes the columns of ``R`` (canonical -> camera, ``p_cam = t + R @ (scale * p_canonical)``).
    :func:`box_corners` lists its corners in the NOCS ``get_3d_bbox`` order
    ``(+x+y+z, +x+y-z, -x+y+z, -x+y-z, +x-y+z, +x-y-z, -x-y+z, -x-y-z)``.

3D IoU (:func:`iou_3d`, :func:`iou_3d_batch`)
    ``legacy=False`` (default): the exact IoU of the two ORIENTED boxes, ``V(A ∩ B) / (V(A) +
    V(B) - V(A ∩ B))``. ``A ∩ B`` is the convex polytope bounded by the 12 face planes; its
    vertices are among the 160 points where three of them meet with no two parallel faces of
    one box: each box's 8 corners that lie inside the other box, and the 2 x 72 points where an
    edge of one box crosses a face plane of the other, within the edge and inside the other box
    (all tests with a tolerance of ``1e-9`` of the pair's size; computed in the boxes' own
    frames). Each face's polygon (its candidates, sorted by angle about their mean) is measured
    with the shoelace formula, and the volume is the divergence-theorem sum ``(1/3) sum_f
    area_f * distance_f`` (distance of face plane f from B's centre); a face of B that lies in a
    face plane of A (identical or flush boxes) is counted once. Tested against Monte-Carlo
    volumes to 1 %. Pairs whose bounding spheres do not meet are 0 without computation.

    ``legacy=True`` reproduces the public NOCS ``compute_3d_iou_new`` (also in Object-DeformNet,
    CenterSnap and SceneGrasp's ``compute_3d_IoU``): both boxes' corners are transformed into
    the camera frame as a ``(3, 8)`` array, then ``np.amax(corners, axis=0)`` /
    ``np.amin(..., axis=0)`` reduce over the WRONG axis: per corner ``k``, the largest and the
    smallest of its three coordinates, ``hi_k = max(x_k, y_k, z_k)``, ``lo_k = min(...)``. The
    "intersection" is ``prod_k (min(hi1_k, hi2_k) - max(lo1_k, lo2_k))`` (0 if any factor is
    negative), the "volumes" ``prod_k (hi_k - lo_k)``, and the IoU their usual ratio (0 where
    that "union" is not positive). The number is not a box overlap, but it is the one those
    papers' tables report.

Symmetric objects (the NOCS protocol, :mod:`scenegrasp.metrics.pose_map`): the IoU of a symmetric
pair is the best over rotations of the prediction about its own y axis (``R @ Ry(theta)``);
the exact mode samples ``theta`` on ``[0, 180)`` every ``symmetric_step_deg`` and refines around
the best sample by ``refine_levels`` halvings; the legacy mode takes NOCS's 20 samples.
"""

from __future__ import annotations

import itertools

import numpy as np

from scenegrasp.geometry.rotations import rot_y

__all__ = ["box_corners", "iou_3d", "iou_3d_batch"]

_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sy in (1, -1) for sx, sz in ((1, 1), (1, -1), (-1, 1), (-1, -1))],
    dtype=np.float64,
)  # NOCS get_3d_bbox order


def box_corners(size_metric: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(8, 3) camera-frame corners of the box of extents ``size_metric`` (3,) (metres), rotation
    ``R`` (3, 3), centre ``t`` (3,), in the NOCS order (module docstring). Batched: (..., 3),
    (..., 3, 3), (..., 3) -> (..., 8, 3)."""
    half = 0.5 * np.asarray(size_metric, np.float64)[..., None, :] * _CORNER_SIGNS
    return (
        np.einsum("...ij,...kj->...ki", np.asarray(R, np.float64), half)
        + np.asarray(t, np.float64)[..., None, :]
    )


def _plane_tables() -> tuple[np.ndarray, np.ndarray]:
    """Static tables of the exact intersection: candidate-vertex triples and face membership.

    Planes 0..5 are box A's (``2 * axis + (0 for +, 1 for -)``), 6..11 box B's. Returns
    ``triples`` (160, 3): the three planes of each candidate vertex, in the order A corners (8),
    B corners (8), A edges x B faces (12 x 6), B edges x A faces (12 x 6); and ``members``
    (12, 40): for each plane the candidates on it.
    """
    corners = [(0 + a, 2 + b, 4 + c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    triples = [*corners, *[tuple(6 + p for p in c) for c in corners]]
    triples += [(e0, e1, 6 + q) for e0, e1 in _EDGES for q in range(6)]
    triples += [(6 + e0, 6 + e1, q) for e0, e1 in _EDGES for q in range(6)]
    tri = np.asarray(triples, dtype=np.int64)
    members = np.stack([np.flatnonzero((tri == f).any(axis=1)) for f in range(12)])
    return tri, members


#: a box's 12 edges as the pairs of face planes that meet there
_EDGES = [
    (2 * i + a, 2 * j + b) for i, j in itertools.combinations(range(3), 2) for a in (0, 1)
    for b in (0, 1)
]  # fmt: skip
_TRIPLES, _MEMBERS = _plane_tables()
_AXIS6 = np.arange(6) // 2  # the box axis each face plane is normal to
_SIGN6 = np.where(np.arange(6) % 2 == 0, 1.0, -1.0)
_CORNER_SIGNS_TRI = np.array(
    [[_SIGN6[a], _SIGN6[b], _SIGN6[c]] for a, b, c in _TRIPLES[:8] - np.array([0, 2, 4])]
)  # (8, 3) sign per axis of each corner, in triple order
_EDGE_AXIS = np.array([3 - _AXIS6[p] - _AXIS6[q] for p, q in _EDGES])  # (12,) free axis
_EDGE_MID = np.zeros((12, 3))  # sign of the edge midpoint per axis (0 on the free axis)
for _e, (_p, _q) in enumerate(_EDGES):
    _EDGE_MID[_e, _AXIS6[_p]], _EDGE_MID[_e, _AXIS6[_q]] = _SIGN6[_p], _SIGN6[_q]
_EDGE_ONEHOT = np.eye(3)[_EDGE_AXIS]  # (12, 3)
# for each of the 12 face planes, the two in-plane coordinates among [A frame xyz, B frame xyz]
_FACE_U = np.array([3 * (f // 6) + (_AXIS6[f % 6] + 1) % 3 for f in range(12)])
_FACE_V = np.array([3 * (f // 6) + (_AXIS6[f % 6] + 2) % 3 for f in range(12)])
_CHUNK = 1024


def _pseudo_angle(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A strictly increasing function of ``atan2(y, x)`` (cheaper; enough for sorting)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        p = x / (np.abs(x) + np.abs(y))
    return np.where(y >= 0, 1.0 - p, p - 1.0)


def _box_vertices(
    hE: np.ndarray, hF: np.ndarray, M: np.ndarray, c: np.ndarray, tol: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Box E's corners and E-edge x F-face points, in both boxes' frames.

    Args:
        hE, hF: (K, 3) half extents. M (K, 3, 3), c (K, 3): E frame -> F frame,
            ``q = M p + c``. tol: (K,).
    Returns:
        corners in E and F frames (K, 8, 3) each and inside-F flags (K, 8); edge points in E
        and F frames (K, 72, 3) each (edge-major, F face minor) and validity (K, 72).
    """
    k = hE.shape[0]
    corner_e = _CORNER_SIGNS_TRI * hE[:, None, :]
    corner_f = corner_e @ M.transpose(0, 2, 1) + c[:, None, :]
    corner_ok = (np.abs(corner_f) <= hF[:, None, :] + tol[:, None, None]).all(-1)

    mid_e = _EDGE_MID * hE[:, None, :]  # (K, 12, 3)
    mid_f = mid_e @ M.transpose(0, 2, 1) + c[:, None, :]
    dir_f = M[:, :, _EDGE_AXIS].transpose(0, 2, 1)  # (K, 12, 3)
    target = _SIGN6 * hF[:, _AXIS6]  # (K, 6): the F face planes, coordinate value
    den = dir_f[:, :, _AXIS6]  # (K, 12, 6)
    ok = np.abs(den) > 1e-12
    s = (target[:, None, :] - mid_f[:, :, _AXIS6]) / np.where(ok, den, 1.0)
    q = mid_f[:, :, None, :] + s[..., None] * dir_f[:, :, None, :]  # (K, 12, 6, 3)
    p = mid_e[:, :, None, :] + s[..., None] * _EDGE_ONEHOT[None, :, None, :]
    ok &= np.abs(s) <= hE[:, _EDGE_AXIS, None] + tol[:, None, None]
    ok &= (np.abs(q) <= hF[:, None, None, :] + tol[:, None, None, None]).all(-1)
    return (
        corner_e,
        corner_f,
        corner_ok,
        p.reshape(k, 72, 3),
        q.reshape(k, 72, 3),
        ok.reshape(k, 72),
    )


def _intersection_volume(
    ca: np.ndarray, Ra: np.ndarray, ha: np.ndarray, cb: np.ndarray, Rb: np.ndarray, hb: np.ndarray
) -> np.ndarray:
    """Exact volume (K,) of the intersection of oriented boxes (centres (K, 3), rotations
    (K, 3, 3), HALF extents (K, 3)); see the module docstring for the method.

    The candidate vertices (:func:`_plane_tables`) are computed in the boxes' own frames:
    corners are known there and an edge meets a face plane at one coordinate of the other box.
    """
    d = cb - ca
    tol = 1e-9 * (ha.sum(1) + hb.sum(1) + np.linalg.norm(d, axis=1))  # (K,)
    M_ab = Ra.transpose(0, 2, 1) @ Rb  # B frame -> A frame rotation
    cb_in_a = (Ra.transpose(0, 2, 1) @ d[..., None])[..., 0]
    ca_in_b = -(Rb.transpose(0, 2, 1) @ d[..., None])[..., 0]
    a_ca, a_cb, a_cok, a_ea, a_eb, a_eok = _box_vertices(
        ha, hb, M_ab.transpose(0, 2, 1), ca_in_b, tol
    )
    b_cb, b_ca, b_cok, b_eb, b_ea, b_eok = _box_vertices(hb, ha, M_ab, cb_in_a, tol)
    coords = np.concatenate(  # (K, 160, 6): A-frame xyz, B-frame xyz of every candidate
        [
            np.concatenate([a_ca, b_ca, a_ea, b_ea], axis=1),
            np.concatenate([a_cb, b_cb, a_eb, b_eb], axis=1),
        ],
        axis=2,
    )
    feasible = np.concatenate([a_cok, b_cok, a_eok, b_eok], axis=1)  # (K, 160)

    # each face's polygon: its feasible candidates sorted by angle about their mean
    face_ok = feasible[:, _MEMBERS]  # (K, 12, 40)
    pu = coords[:, _MEMBERS, _FACE_U[:, None]]
    pv = coords[:, _MEMBERS, _FACE_V[:, None]]
    count = face_ok.sum(axis=2)  # (K, 12)
    denom = np.maximum(count, 1)[..., None]
    pu -= np.where(face_ok, pu, 0.0).sum(2, keepdims=True) / denom
    pv -= np.where(face_ok, pv, 0.0).sum(2, keepdims=True) / denom
    angle = np.where(face_ok, _pseudo_angle(pu, pv), np.inf)
    order = np.argsort(angle, axis=2)
    # the infeasible tail repeats the last feasible point: zero-length edges
    fill = np.minimum(np.arange(_MEMBERS.shape[1]), np.maximum(count - 1, 0)[..., None])
    order = np.take_along_axis(order, fill, axis=2)
    su, sv = np.take_along_axis(pu, order, axis=2), np.take_along_axis(pv, order, axis=2)
    cross = su * np.roll(sv, -1, axis=2) - np.roll(su, -1, axis=2) * sv
    area = 0.5 * np.abs(cross.sum(axis=2)) * (count >= 3)  # (K, 12)

    # distance of each face plane from B's centre (the divergence-theorem reference point)
    height_a = ha[:, _AXIS6] - _SIGN6 * cb_in_a[:, _AXIS6]  # (K, 6)
    height_b = hb[:, _AXIS6]
    # a B face lying in an A face plane is the same face: count it once
    cos = _SIGN6[:, None] * _SIGN6[None, :] * M_ab[:, _AXIS6][:, :, _AXIS6]  # (K, 6, 6)
    same = (cos > 1 - 1e-9) & (
        np.abs(height_a[:, :, None] - height_b[:, None, :]) <= tol[:, None, None]
    )
    area[:, 6:] *= ~same.any(axis=1)
    vol = (area * np.concatenate([height_a, height_b], axis=1)).sum(axis=1) / 3.0
    return np.clip(vol, 0.0, np.minimum(ha.prod(1), hb.prod(1)) * 8.0)


def _exact_iou(
    ea: np.ndarray, Ra: np.ndarray, ta: np.ndarray, eb: np.ndarray, Rb: np.ndarray, tb: np.ndarray
) -> np.ndarray:
    """Exact oriented-box IoU (K,) from full extents (K, 3), rotations, centres; chunked."""
    ha, hb = 0.5 * ea, 0.5 * eb
    out = np.zeros(ea.shape[0])
    reach = np.linalg.norm(ha, axis=1) + np.linalg.norm(hb, axis=1)
    live = np.flatnonzero(np.linalg.norm(ta - tb, axis=1) < reach)  # bounding spheres meet
    for s in range(0, live.size, _CHUNK):
        idx = live[s : s + _CHUNK]
        inter = _intersection_volume(ta[idx], Ra[idx], ha[idx], tb[idx], Rb[idx], hb[idx])
        union = 8.0 * (ha[idx].prod(1) + hb[idx].prod(1)) - inter
        out[idx] = inter / union
    return out


def _legacy_iou(
    ea: np.ndarray, Ra: np.ndarray, ta: np.ndarray, eb: np.ndarray, Rb: np.ndarray, tb: np.ndarray
) -> np.ndarray:
    """The NOCS ``asymmetric_3d_iou`` with its axis-0 reduction (module docstring), (K,)."""
    c1, c2 = box_corners(ea, Ra, ta), box_corners(eb, Rb, tb)  # (K, 8, 3)
    hi1, lo1, hi2, lo2 = c1.max(2), c1.min(2), c2.max(2), c2.min(2)  # per corner over x, y, z
    overlap = np.minimum(hi1, hi2) - np.maximum(lo1, lo2)  # (K, 8)
    inter = np.where(overlap.min(1) < 0, 0.0, overlap.prod(1))
    union = (hi1 - lo1).prod(1) + (hi2 - lo2).prod(1) - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def iou_3d_batch(
    pred_extents: np.ndarray,
    pred_R: np.ndarray,
    pred_t: np.ndarray,
    gt_extents: np.ndarray,
    gt_R: np.ndarray,
    gt_t: np.ndarray,
    symmetric: np.ndarray,
    *,
    legacy: bool = False,
    symmetric_step_deg: float = 5.0,
    refine_levels: int = 6,
) -> np.ndarray:
    """IoU (K,) of K (prediction, GT) box pairs: metric extents (K, 3), rotations (K, 3, 3),
    centres (K, 3); ``symmetric`` (K,) bool picks the best-over-y-rotations rule, searched every
    ``symmetric_step_deg`` then refined by ``refine_levels`` halvings (module docstring)."""
    args = [
        np.asarray(a, np.float64) for a in (pred_extents, pred_R, pred_t, gt_extents, gt_R, gt_t)
    ]
    ea, Ra, ta, eb, Rb, tb = args
    sym = np.asarray(symmetric, bool).reshape(-1)
    fn = _legacy_iou if legacy else _exact_iou
    out = np.zeros(ea.shape[0])
    plain = np.flatnonzero(~sym)
    if plain.size:
        out[plain] = fn(ea[plain], Ra[plain], ta[plain], eb[plain], Rb[plain], tb[plain])
    sy = np.flatnonzero(sym)
    if sy.size == 0:
        return out
    if legacy:
        thetas = 2 * np.pi * np.arange(20) / 20.0
    else:
        thetas = np.deg2rad(np.arange(0.0, 180.0, symmetric_step_deg))

    def at(idx: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """IoU of pairs ``sy[idx]`` with the prediction turned by ``theta`` (same shape)."""
        k = sy[idx]
        R = np.einsum("kij,kjl->kil", Ra[k], rot_y(theta))
        return fn(ea[k], R, ta[k], eb[k], Rb[k], tb[k])

    n, m = sy.size, thetas.size
    grid_idx = np.repeat(np.arange(n), m)
    vals = at(grid_idx, np.tile(thetas, n)).reshape(n, m)
    best_i = vals.argmax(1)
    best, theta = vals[np.arange(n), best_i], thetas[best_i]
    if not legacy:
        live = np.flatnonzero(best > 0)
        step = np.deg2rad(symmetric_step_deg) / 2
        for _ in range(refine_levels if live.size else 0):
            for sign in (-1.0, 1.0):
                cand = theta[live] + sign * step
                v = at(live, cand)
                better = v > best[live]
                best[live[better]], theta[live[better]] = v[better], cand[better]
            step /= 2
    out[sy] = best
    return out


def iou_3d(
    pred_box: tuple[np.ndarray, np.ndarray, np.ndarray],
    gt_box: tuple[np.ndarray, np.ndarray, np.ndarray],
    *,
    symmetric: bool,
    legacy: bool = False,
    symmetric_step_deg: float = 5.0,
    refine_levels: int = 6,
) -> float:
    """3D IoU of two boxes, each ``(extents (3,) m, R (3, 3), t (3,))``; ``symmetric`` takes
    the best over rotations of the prediction about its y axis (module docstring)."""
    (ea, Ra, ta), (eb, Rb, tb) = pred_box, gt_box
    res = iou_3d_batch(
        np.reshape(ea, (1, 3)), np.reshape(Ra, (1, 3, 3)), np.reshape(ta, (1, 3)),
        np.reshape(eb, (1, 3)), np.reshape(Rb, (1, 3, 3)), np.reshape(tb, (1, 3)),
        np.array([symmetric]), legacy=legacy, symmetric_step_deg=symmetric_step_deg,
        refine_levels=refine_levels,
    )  # fmt: skip
    return float(res[0])
