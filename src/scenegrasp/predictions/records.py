"""The prediction records (grasps, objects, frames, sets), their flat arrays and their file."""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.geometry.transforms import similarity_matrix
from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.predictions.format import (
    _EXPECTED,
    _SHAPES,
    FORMAT_VERSION,
    KIND,
    PredictionFormatError,
)
from scenegrasp.predictions.validation import _validate_arrays
from scenegrasp.utils.io import atomic_path
from scenegrasp.utils.safe_npz import npz_members, read_npz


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
