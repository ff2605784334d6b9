"""Checks of a prediction set's flat arrays and of predicted objects, naming the frame and object."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.predictions.format import (
    _DTYPES,
    _EXPECTED,
    _OBJECT_KEYS,
    _SHAPES,
    CLASS_IDS,
    ROTATION_TOL,
    PredictionFormatError,
)


class _Where:
    """Names frames and objects in messages: ``<source>: frame 'x', object 2 (mug)``."""

    def __init__(self, source: str, arrays: dict[str, np.ndarray]) -> None:
        self.source = source
        self.arrays = arrays

    def obj(self, i: int) -> str:
        of = self.arrays["object_frame"]
        f = int(of[i])
        k = i - int(np.searchsorted(of, f, side="left"))
        cid = int(self.arrays["class_id"][i])
        cat = ID_TO_CATEGORY.get(cid)
        name = f" ({cat.name})" if cat is not None and cid != 0 else ""
        return f"{self.source}: frame {str(self.arrays['frame_ids'][f])!r}, object {k}{name}"

    def fail(self, message: str) -> PredictionFormatError:
        return PredictionFormatError(f"{self.source}: {message}")


def _first(bad: np.ndarray) -> int | None:
    """Index of the first True along axis 0 of a (any-dim) mask, reduced over other axes."""
    if bad.shape[0] == 0:
        return None
    flat = bad.reshape(bad.shape[0], -1).any(axis=1) if bad.ndim > 1 else bad
    idx = np.flatnonzero(flat)
    return int(idx[0]) if idx.size else None


def _check_shapes(arrays: dict[str, np.ndarray], where: _Where) -> None:
    missing = [k for k in _SHAPES if k not in arrays]
    if missing:
        raise where.fail(
            f"missing arrays {missing}: not a complete scenegrasp predictions file; {_EXPECTED}"
        )
    lengths: dict[str, tuple[int, str]] = {}
    for key, (length, tail, kind) in _SHAPES.items():
        arr = arrays[key]
        if arr.ndim != 1 + len(tail) or tuple(arr.shape[1:]) != tail:
            want = "(" + ", ".join([length, *map(str, tail)]) + ("," if not tail else "") + ")"
            raise where.fail(f"'{key}' must have shape {want}, got {arr.shape}")
        ok_kind = arr.dtype.kind in ("iu" if kind == "i" else "f" if kind == "f" else "U")
        if not (ok_kind or (kind == "f" and arr.dtype.kind in "iu" and arr.size == 0)):
            raise where.fail(f"'{key}' must be of dtype kind {kind!r}, got {arr.dtype}")
        n = arr.shape[0]
        if length in lengths and lengths[length][0] != n:
            other, first = lengths[length][1], lengths[length][0]
            raise where.fail(f"'{key}' has {n} rows but '{other}' has {first}")
        lengths.setdefault(length, (n, key))


def _check_index(
    arrays: dict[str, np.ndarray], key: str, n: int, target: str, where: _Where
) -> None:
    idx = arrays[key]
    if idx.size == 0:
        return
    if idx.min() < 0 or idx.max() >= n:
        raise where.fail(f"'{key}' has indices outside 0..{n - 1} (the {target})")
    if np.any(np.diff(idx) < 0):
        raise where.fail(f"'{key}' must be non-decreasing (each {target}'s rows contiguous)")


def _check_rotations(R: np.ndarray, tol: float) -> np.ndarray:
    """(K,) True where (K, 3, 3) ``R`` is not orthonormal with det +1 (within ``tol``)."""
    a, b, c = (np.ascontiguousarray(R[:, :, i]) for i in range(3))  # columns, (K, 3) each

    def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", u, v)

    err = np.abs(dot(a, a) - 1)
    for value in (dot(b, b) - 1, dot(c, c) - 1, dot(a, b), dot(a, c), dot(b, c)):
        err = np.maximum(err, np.abs(value))
    det = dot(a, np.cross(b, c))
    return ~(err <= tol) | ~(det > 0)


def _check_object_values(arrays: dict[str, np.ndarray], where: _Where) -> None:
    """Class ids, finiteness, ranges and rotations of the objects (first failure raises)."""
    cls = arrays["class_id"]
    bad = _first(~np.isin(cls, CLASS_IDS))
    if bad is not None:
        raise PredictionFormatError(
            f"{where.obj(bad)}: unknown class id {int(cls[bad])} (valid: {list(CLASS_IDS)}; "
            "distractors, class 0, are not predicted)"
        )
    for key in _OBJECT_KEYS[1:]:
        bad = _first(~np.isfinite(arrays[key]))
        if bad is not None:
            raise PredictionFormatError(f"{where.obj(bad)}: {key} has NaN or inf")
    score = arrays["score"]
    bad = _first((score < 0) | (score > 1))
    if bad is not None:
        raise PredictionFormatError(
            f"{where.obj(bad)}: score {float(score[bad]):g} is outside [0, 1]"
        )
    bad = _first(~(arrays["scale"] > 0))
    if bad is not None:
        raise PredictionFormatError(
            f"{where.obj(bad)}: scale must be > 0, got {float(arrays['scale'][bad]):g}"
        )
    bad = _first(~(arrays["size"] > 0))
    if bad is not None:
        raise PredictionFormatError(f"{where.obj(bad)}: size must be 3 positive extents, "
                                    f"got {arrays['size'][bad].tolist()}")  # fmt: skip
    R = arrays["rotation"]
    bad = _first(_check_rotations(R, ROTATION_TOL))
    if bad is not None:
        err = np.abs(R[bad].T @ R[bad] - np.eye(3)).max()
        raise PredictionFormatError(
            f"{where.obj(bad)}: rotation is not orthonormal with det +1 "
            f"(max |R^T R - I| = {err:.2e}, tolerance {ROTATION_TOL:g}; det = "
            f"{np.linalg.det(R[bad]):.4f})"
        )


def _check_points_and_grasps(arrays: dict[str, np.ndarray], where: _Where) -> None:
    for key, owner_key in (
        ("points", "point_object"),
        ("points_canonical", "canonical_point_object"),
    ):
        bad = _first(~np.isfinite(arrays[key]))
        if bad is not None:
            raise PredictionFormatError(
                f"{where.obj(int(arrays[owner_key][bad]))}: {key} has NaN or inf"
            )
    owner = arrays["grasp_object"]
    poses, widths, gscores = arrays["grasp_poses"], arrays["grasp_widths"], arrays["grasp_scores"]
    starts = np.searchsorted(owner, owner, side="left")

    def at(g: int) -> str:
        return f"{where.obj(int(owner[g]))}, grasp {g - int(starts[g])}"

    for key, arr in (("pose", poses), ("width", widths), ("score", gscores)):
        bad = _first(~np.isfinite(arr))
        if bad is not None:
            raise PredictionFormatError(f"{at(bad)}: grasp {key} has NaN or inf")
    bad = _first((gscores < 0) | (gscores > 1))
    if bad is not None:
        raise PredictionFormatError(
            f"{at(bad)}: grasp score {float(gscores[bad]):g} is outside [0, 1]"
        )
    bad = _first(widths < 0)
    if bad is not None:
        raise PredictionFormatError(f"{at(bad)}: grasp width {float(widths[bad]):g} is negative")
    last = np.abs(poses[:, 3, :] - np.array([0, 0, 0, 1], dtype=poses.dtype)).max(axis=1)
    bad = _first(~(last <= 1e-6) | _check_rotations(poses[:, :3, :3], ROTATION_TOL))
    if bad is not None:
        raise PredictionFormatError(
            f"{at(bad)}: grasp pose is not rigid (rotation not orthonormal with det +1 within "
            f"{ROTATION_TOL:g}, or last row not [0, 0, 0, 1])"
        )


def _validate_arrays(arrays: dict[str, np.ndarray], source: str) -> dict[str, np.ndarray]:
    """Check every array (module docstring) and return them in the documented dtypes."""
    where = _Where(source, arrays)
    _check_shapes(arrays, where)
    arrays = {k: (arrays[k].astype(_DTYPES[k], copy=False) if k in _DTYPES else arrays[k])
              for k in _SHAPES}  # fmt: skip
    where.arrays = arrays
    ids = arrays["frame_ids"].tolist()
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})[:5]
        raise where.fail(f"duplicate frame ids {dup}")
    if any(not i for i in ids):
        raise where.fail("empty frame id")
    n_obj = arrays["class_id"].shape[0]
    _check_index(arrays, "object_frame", len(ids), "frame", where)
    for key in ("point_object", "canonical_point_object", "grasp_object"):
        _check_index(arrays, key, n_obj, "object", where)
    _check_object_values(arrays, where)
    _check_points_and_grasps(arrays, where)
    return arrays


def validate_objects(frame_id: str, objects: Sequence[Any], source: str = "predictions") -> None:
    """Check the pose fields of one frame's objects (class id, score, rotation, translation,
    scale, size; anything with those attributes); raises :class:`PredictionFormatError` naming
    the frame and object."""
    n = len(objects)
    arrays = {
        "frame_ids": np.array([frame_id]),
        "object_frame": np.zeros(n, np.int64),
        "class_id": np.array([int(o.class_id) for o in objects], np.int64),
        "score": np.array([float(o.score) for o in objects], np.float64),
        "scale": np.array([float(o.scale) for o in objects], np.float64),
    }
    for key, shape in (("rotation", (3, 3)), ("translation", (3,)), ("size", (3,))):
        vals = [np.asarray(getattr(o, key), np.float64) for o in objects]
        for k, v in enumerate(vals):
            if v.shape != shape:
                raise PredictionFormatError(
                    f"{source}: frame {frame_id!r}, object {k}: {key} must have shape {shape}, "
                    f"got {v.shape}"
                )
        arrays[key] = np.stack(vals) if vals else np.zeros((0, *shape))
    _check_object_values(arrays, _Where(source, arrays))
