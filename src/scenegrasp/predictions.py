"""The prediction format: what any method writes so that :mod:`scenegrasp.evaluation` can score it.

Per frame, per detected object (camera frame, metres; the pose convention of
:mod:`scenegrasp.nocs.frame`, ``p_cam = t + R @ (scale * p_canonical)``):

* ``class_id`` 1..6 (bottle, bowl, camera, can, laptop, mug; distractors are not predicted),
  ``score`` in [0, 1];
* ``rotation`` (3, 3) orthonormal with det +1, ``translation`` (3,), ``scale`` (bounding-box
  diagonal, > 0), ``size`` (3,) canonical box extents (unit-diagonal units, > 0; the metric box
  is ``scale * size``);
* ``points`` (N, 3) camera-frame shape points and ``points_canonical`` (M, 3), both optional
  (N, M may be 0);
* ``grasps``: ``poses`` (G, 4, 4) camera frame (rigid), ``widths`` (G,) m (>= 0), ``scores``
  (G,) in [0, 1] (G may be 0).

A :class:`PredictionSet` (``frames: {frame_id: FramePrediction}``, ``meta``) is stored as ONE
``.npz`` per split (``np.savez``, no pickles), flat arrays concatenated over frames / objects
with index arrays (every index array non-decreasing, so that each frame's objects and each
object's points and grasps are contiguous, in order):

=========================  ============  ==========  ==============================================
key                        shape         dtype       meaning
=========================  ============  ==========  ==============================================
``meta``                   ()            str         JSON: ``kind`` ("scenegrasp.predictions"),
                                                     ``format_version`` (1), ``method``,
                                                     ``created`` (``time_utc``,
                                                     ``scenegrasp_version``), anything else
``frame_ids``              (F,)          str         frame ids (unique, non-empty)
``object_frame``           (O,)          int64       object -> index into ``frame_ids``
``class_id``               (O,)          int64       1..6
``score``                  (O,)          float64     [0, 1]
``rotation``               (O, 3, 3)     float64     canonical -> camera
``translation``            (O, 3)        float64     metres
``scale``                  (O,)          float64     bbox diagonal, metres
``size``                   (O, 3)        float64     canonical extents
``point_object``           (N,)          int64       point -> object index
``points``                 (N, 3)        float32     camera frame, metres
``canonical_point_object`` (M,)          int64       canonical point -> object index
``points_canonical``       (M, 3)        float32     canonical frame
``grasp_object``           (G,)          int64       grasp -> object index
``grasp_poses``            (G, 4, 4)     float32     camera frame
``grasp_widths``           (G,)          float32     metres
``grasp_scores``           (G,)          float32     [0, 1]
=========================  ============  ==========  ==============================================

A frame listed with no objects means "seen, nothing detected"; a GT frame that is not listed at
all is *missing*: the evaluator counts its GT objects as misses and reports how many frames were
missing (:func:`missing_frames`); a listed frame that is not in the GT is an error
(:func:`align_frames`).

:meth:`PredictionSet.save` validates and writes atomically; :meth:`PredictionSet.load` validates
everything (file kind and version, keys, shapes, index consistency, finiteness of poses, scales,
sizes, scores, points and grasps, rotations orthonormal to :data:`ROTATION_TOL`, scores in [0, 1],
class ids) and raises :class:`PredictionFormatError` naming the file and the first bad frame and
object. Validation is vectorised: 1000 frames x 5 objects x 200 grasps load in well under 1 s.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.config import ScenegraspError
from scenegrasp.geometry.transforms import similarity_matrix
from scenegrasp.objects.categories import CATEGORIES, ID_TO_CATEGORY
from scenegrasp.utils.io import atomic_path
from scenegrasp.utils.safe_npz import npz_members, read_npz

__all__ = [
    "FORMAT_VERSION",
    "KIND",
    "ROTATION_TOL",
    "FramePrediction",
    "Grasps",
    "PredictedObject",
    "PredictionFormatError",
    "PredictionSet",
    "align_frames",
    "extra_frames",
    "load_predictions",
    "missing_frames",
    "save_predictions",
    "validate_objects",
]

FORMAT_VERSION = 1
KIND = "scenegrasp.predictions"
#: max |R^T R - I| of an accepted rotation (object and grasp rotations)
ROTATION_TOL = 1e-4
#: the predictable classes (1..6)
CLASS_IDS: tuple[int, ...] = tuple(c.nocs_id for c in CATEGORIES.values())

_OBJECT_KEYS = ("class_id", "score", "rotation", "translation", "scale", "size")
_SHAPES: dict[str, tuple[str, tuple[int, ...], str]] = {
    # key: (length key, trailing shape, dtype kind: i int, f float, U str)
    "frame_ids": ("F", (), "U"),
    "object_frame": ("O", (), "i"),
    "class_id": ("O", (), "i"),
    "score": ("O", (), "f"),
    "rotation": ("O", (3, 3), "f"),
    "translation": ("O", (3,), "f"),
    "scale": ("O", (), "f"),
    "size": ("O", (3,), "f"),
    "point_object": ("N", (), "i"),
    "points": ("N", (3,), "f"),
    "canonical_point_object": ("M", (), "i"),
    "points_canonical": ("M", (3,), "f"),
    "grasp_object": ("G", (), "i"),
    "grasp_poses": ("G", (4, 4), "f"),
    "grasp_widths": ("G", (), "f"),
    "grasp_scores": ("G", (), "f"),
}
_DTYPES = {
    "object_frame": np.int64, "class_id": np.int64, "score": np.float64,
    "rotation": np.float64, "translation": np.float64, "scale": np.float64, "size": np.float64,
    "point_object": np.int64, "points": np.float32, "canonical_point_object": np.int64,
    "points_canonical": np.float32, "grasp_object": np.int64, "grasp_poses": np.float32,
    "grasp_widths": np.float32, "grasp_scores": np.float32,
}  # fmt: skip


class PredictionFormatError(ScenegraspError, ValueError):
    """Predictions that cannot be evaluated (bad file, shapes, values, frames)."""


_EXPECTED = (
    "expected a scenegrasp predictions .npz (written by PredictionSet.save or scenegrasp "
    "predict): write it again"
)


# --------------------------------------------------------------------------------------------
# Data classes


def _array(value: Any, dtype: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``value`` as an array of ``dtype`` with ``shape`` (-1 = any length), or raise."""
    arr = np.asarray(value, dtype=dtype)
    if arr.ndim != len(shape) or any(s not in (-1, n) for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"
        raise PredictionFormatError(f"{what} must have shape {want}, got {arr.shape}")
    return arr


@dataclass
class Grasps:
    """Scored grasps: ``poses`` (G, 4, 4) camera frame, ``widths`` (G,) m, ``scores`` (G,)."""

    poses: np.ndarray
    widths: np.ndarray
    scores: np.ndarray

    def __post_init__(self) -> None:
        self.poses = _array(self.poses, np.float32, (-1, 4, 4), "grasp poses")
        self.widths = _array(self.widths, np.float32, (-1,), "grasp widths")
        self.scores = _array(self.scores, np.float32, (-1,), "grasp scores")
        n = self.poses.shape[0]
        if self.widths.shape[0] != n or self.scores.shape[0] != n:
            raise PredictionFormatError(
                f"{n} grasp poses but {self.widths.shape[0]} widths and "
                f"{self.scores.shape[0]} scores"
            )

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    @classmethod
    def empty(cls) -> Grasps:
        return cls(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0))

    @classmethod
    def concatenate(cls, parts: Iterable[Grasps]) -> Grasps:
        parts = list(parts)
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([g.poses for g in parts]),
            np.concatenate([g.widths for g in parts]),
            np.concatenate([g.scores for g in parts]),
        )


def _no_points() -> np.ndarray:
    return np.zeros((0, 3), dtype=np.float32)


@dataclass
class PredictedObject:
    """One detected object (see the module docstring for units and conventions)."""

    class_id: int
    score: float
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    size: np.ndarray
    points: np.ndarray = field(default_factory=_no_points)
    points_canonical: np.ndarray = field(default_factory=_no_points)
    grasps: Grasps = field(default_factory=Grasps.empty)

    def __post_init__(self) -> None:
        # shapes and dtypes only: values are checked by validate_objects / save / load
        self.class_id = int(self.class_id)
        self.score = float(self.score)
        self.scale = float(self.scale)
        self.rotation = _array(self.rotation, np.float64, (3, 3), "rotation")
        self.translation = _array(self.translation, np.float64, (3,), "translation")
        self.size = _array(self.size, np.float64, (3,), "size")
        self.points = _array(self.points, np.float32, (-1, 3), "points")
        self.points_canonical = _array(
            self.points_canonical, np.float32, (-1, 3), "points_canonical"
        )
        if not isinstance(self.grasps, Grasps):
            raise PredictionFormatError(f"grasps must be a Grasps, got {type(self.grasps)}")

    @property
    def category(self) -> str:
        cat = ID_TO_CATEGORY.get(self.class_id)
        return cat.name if cat is not None else f"class_{self.class_id}"

    def pose_matrix(self) -> np.ndarray:
        """(4, 4) similarity ``[[s R, t], [0, 1]]`` mapping canonical to camera points."""
        return similarity_matrix(self.rotation, self.translation, self.scale)


@dataclass
class FramePrediction:
    """All objects predicted in one frame."""

    frame_id: str
    objects: list[PredictedObject] = field(default_factory=list)

    def grasps(self) -> Grasps:
        """The grasps of all objects of the frame, concatenated in object order."""
        return Grasps.concatenate(o.grasps for o in self.objects)


@dataclass
class PredictionSet:
    """Predictions of one method on one split: ``frames`` by id (insertion order is kept) and
    ``meta`` (``method`` is required to save; anything JSON-serialisable besides)."""

    frames: dict[str, FramePrediction] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_frames(cls, frames: Iterable[FramePrediction], **meta: Any) -> PredictionSet:
        out: dict[str, FramePrediction] = {}
        for f in frames:
            if f.frame_id in out:
                raise PredictionFormatError(f"frame {f.frame_id!r} is given twice")
            out[f.frame_id] = f
        return cls(out, dict(meta))

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def method(self) -> str:
        return str(self.meta.get("method", ""))

    def save(self, path: str | os.PathLike[str], *, compress: bool = False) -> Path:
        """Validate and write the ``.npz`` atomically (module docstring); returns ``path``."""
        return save_predictions(self, path, compress=compress)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> PredictionSet:
        """Read and validate a predictions file (module docstring)."""
        return load_predictions(path)


# --------------------------------------------------------------------------------------------
# Flat arrays <-> objects


def _flatten(ps: PredictionSet) -> dict[str, np.ndarray]:
    """The file's arrays (without ``meta``) of a prediction set."""
    objs: list[PredictedObject] = []
    obj_frame: list[int] = []
    for f_idx, (fid, frame) in enumerate(ps.frames.items()):
        if frame.frame_id != fid:
            raise PredictionFormatError(
                f"frame stored under {fid!r} has frame_id {frame.frame_id!r}"
            )
        objs.extend(frame.objects)
        obj_frame.extend([f_idx] * len(frame.objects))
    n = len(objs)

    def stack(values: list[np.ndarray], shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        return np.stack(values).astype(dtype) if values else np.zeros((0, *shape), dtype)

    def owner(counts: list[int]) -> np.ndarray:
        return np.repeat(np.arange(n, dtype=np.int64), counts)

    grasps = [o.grasps for o in objs]
    return {
        "frame_ids": np.array(list(ps.frames), dtype=str).reshape(-1),
        "object_frame": np.asarray(obj_frame, dtype=np.int64),
        "class_id": np.array([o.class_id for o in objs], dtype=np.int64),
        "score": np.array([o.score for o in objs], dtype=np.float64),
        "rotation": stack([o.rotation for o in objs], (3, 3), np.float64),
        "translation": stack([o.translation for o in objs], (3,), np.float64),
        "scale": np.array([o.scale for o in objs], dtype=np.float64),
        "size": stack([o.size for o in objs], (3,), np.float64),
        "point_object": owner([len(o.points) for o in objs]),
        "points": np.concatenate([_no_points(), *(o.points for o in objs)]),
        "canonical_point_object": owner([len(o.points_canonical) for o in objs]),
        "points_canonical": np.concatenate([_no_points(), *(o.points_canonical for o in objs)]),
        "grasp_object": owner([len(g) for g in grasps]),
        "grasp_poses": np.concatenate(
            [np.zeros((0, 4, 4), np.float32), *(g.poses for g in grasps)]
        ),
        "grasp_widths": np.concatenate([np.zeros(0, np.float32), *(g.widths for g in grasps)]),
        "grasp_scores": np.concatenate([np.zeros(0, np.float32), *(g.scores for g in grasps)]),
    }


def _bounds(owner: np.ndarray, n: int) -> np.ndarray:
    """(n + 1,) start offsets of each owner's contiguous run in a sorted index array."""
    return np.searchsorted(owner, np.arange(n + 1), side="left")


def _unflatten(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> PredictionSet:
    n_obj = arrays["class_id"].shape[0]
    fb = _bounds(arrays["object_frame"], arrays["frame_ids"].shape[0])
    pb = _bounds(arrays["point_object"], n_obj)
    cb = _bounds(arrays["canonical_point_object"], n_obj)
    gb = _bounds(arrays["grasp_object"], n_obj)
    cls, score, scale = (arrays[k].tolist() for k in ("class_id", "score", "scale"))
    objs = [
        PredictedObject(
            class_id=cls[i],
            score=score[i],
            rotation=arrays["rotation"][i],
            translation=arrays["translation"][i],
            scale=scale[i],
            size=arrays["size"][i],
            points=arrays["points"][pb[i] : pb[i + 1]],
            points_canonical=arrays["points_canonical"][cb[i] : cb[i + 1]],
            grasps=Grasps(
                arrays["grasp_poses"][gb[i] : gb[i + 1]],
                arrays["grasp_widths"][gb[i] : gb[i + 1]],
                arrays["grasp_scores"][gb[i] : gb[i + 1]],
            ),
        )
        for i in range(n_obj)
    ]
    frames = {
        str(fid): FramePrediction(str(fid), objs[fb[f] : fb[f + 1]])
        for f, fid in enumerate(arrays["frame_ids"].tolist())
    }
    return PredictionSet(frames, meta)


# --------------------------------------------------------------------------------------------
# Validation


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


# --------------------------------------------------------------------------------------------
# Files


def _meta_for_save(ps: PredictionSet) -> str:
    meta = dict(ps.meta)
    method = meta.get("method")
    if not isinstance(method, str) or not method:
        raise PredictionFormatError("meta['method'] (the method's name) is required to save")
    from scenegrasp import __version__

    meta["kind"], meta["format_version"] = KIND, FORMAT_VERSION
    meta.setdefault(
        "created",
        {"time_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
         "scenegrasp_version": __version__},
    )  # fmt: skip
    try:
        return json.dumps(meta, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise PredictionFormatError(f"meta is not JSON-serialisable: {exc}") from exc


def save_predictions(
    ps: PredictionSet, path: str | os.PathLike[str], *, compress: bool = False
) -> Path:
    """Validate ``ps`` and write it to ``path`` (``.npz``, atomically); returns ``path``."""
    path = Path(path)
    meta = _meta_for_save(ps)
    arrays = _validate_arrays(_flatten(ps), f"predictions for {path}")
    payload: dict[str, Any] = {**arrays, "meta": np.array(meta)}
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        if compress:
            np.savez_compressed(fh, **payload)
        else:
            np.savez(fh, **payload)
    return path


def _read_meta(raw: Any, path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(str(raw[()]))
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise PredictionFormatError(f"{path}: 'meta' is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise PredictionFormatError(f"{path}: 'meta' must be a JSON object")
    if meta.get("kind") != KIND:
        raise PredictionFormatError(
            f"{path}: not a scenegrasp predictions file (kind {meta.get('kind')!r}, "
            f"expected {KIND!r}); {_EXPECTED}"
        )
    if meta.get("format_version") != FORMAT_VERSION:
        raise PredictionFormatError(
            f"{path}: predictions format version {meta.get('format_version')!r}, but this "
            f"scenegrasp reads version {FORMAT_VERSION}: write it again with this version"
        )
    return meta


def load_predictions(path: str | os.PathLike[str]) -> PredictionSet:
    """Read and validate a predictions file (module docstring).

    The file is read by :func:`scenegrasp.utils.safe_npz.read_npz`: nothing is unpickled (an
    object array is refused unread), and an archive whose members declare far more than it
    could hold (a zip bomb) or whose ``.npy`` headers disagree with their declared sizes is
    refused before anything big is decompressed or allocated."""
    path = Path(path)
    if not path.is_file():
        raise PredictionFormatError(f"{path}: no such predictions file")
    members = npz_members(path)
    if members and "meta" not in members:
        shown = ", ".join(repr(m) for m in members[:6]) + (" ..." if len(members) > 6 else "")
        raise PredictionFormatError(
            f"{path}: no 'meta' entry (it holds {shown}): not a scenegrasp predictions file; "
            f"{_EXPECTED}"
        )
    arrays = read_npz(path, {"meta", *_SHAPES}, expected=_EXPECTED, error=PredictionFormatError)
    if "meta" not in arrays:
        raise PredictionFormatError(
            f"{path}: no 'meta' entry: not a scenegrasp predictions file; {_EXPECTED}"
        )
    meta = _read_meta(arrays.pop("meta"), path)
    return _unflatten(_validate_arrays(arrays, str(path)), meta)


# --------------------------------------------------------------------------------------------
# Frames against the ground truth


def missing_frames(predictions: PredictionSet, gt_frame_ids: Iterable[str]) -> list[str]:
    """GT frames without predictions, in GT order (their GT objects count as misses)."""
    return [f for f in gt_frame_ids if f not in predictions.frames]


def extra_frames(predictions: PredictionSet, gt_frame_ids: Iterable[str]) -> list[str]:
    """Predicted frames that are not in the GT, in prediction order (an error to evaluate)."""
    gt = set(gt_frame_ids)
    return [f for f in predictions.frames if f not in gt]


def align_frames(
    predictions: PredictionSet, gt_frame_ids: Sequence[str]
) -> list[FramePrediction | None]:
    """The predictions of each GT frame, in GT order (``None`` for a missing frame).

    Raises:
        PredictionFormatError: some predicted frames are not in the GT (lists them).
    """
    extra = extra_frames(predictions, gt_frame_ids)
    if extra:
        shown = ", ".join(repr(f) for f in extra[:5]) + (" ..." if len(extra) > 5 else "")
        method = f" of {predictions.method!r}" if predictions.method else ""
        raise PredictionFormatError(
            f"{len(extra)} predicted frame(s){method} are not in the ground truth: {shown}"
        )
    return [predictions.frames.get(f) for f in gt_frame_ids]
