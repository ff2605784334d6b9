"""The prediction file format: exact round trip, and every bad input named by file, frame, object."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from scenegrasp.config import ScenegraspError
from scenegrasp.predictions import (
    FORMAT_VERSION,
    KIND,
    FramePrediction,
    Grasps,
    PredictedObject,
    PredictionFormatError,
    PredictionSet,
    align_frames,
    extra_frames,
    missing_frames,
    validate_objects,
)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _grasps(rng: np.random.Generator, n: int) -> Grasps:
    poses = np.tile(np.eye(4), (n, 1, 1))
    for g in range(n):
        poses[g, :3, :3] = _rotation(rng)
        poses[g, :3, 3] = rng.normal(0, 0.1, 3)
    return Grasps(poses, rng.uniform(0, 0.08, n), rng.uniform(0, 1, n))


def _object(rng: np.random.Generator, cid: int, n_points: int, n_canon: int, n_grasps: int):
    return PredictedObject(
        class_id=cid,
        score=float(rng.uniform()),
        rotation=_rotation(rng),
        translation=rng.normal(0, 0.3, 3),
        scale=float(rng.uniform(0.1, 0.4)),
        size=rng.uniform(0.3, 0.8, 3),
        points=rng.normal(size=(n_points, 3)),
        points_canonical=rng.uniform(-0.5, 0.5, (n_canon, 3)),
        grasps=_grasps(rng, n_grasps),
    )


def _set(seed: int = 0) -> PredictionSet:
    rng = np.random.default_rng(seed)
    frames = [
        FramePrediction(
            "real_test/scene_1/0000", [_object(rng, 6, 5, 5, 3), _object(rng, 1, 0, 0, 0)]
        ),
        FramePrediction("real_test/scene_1/0001", []),  # seen, nothing detected
        FramePrediction(
            "real_test/scene_2/0000",
            [_object(rng, 3, 0, 4, 2), _object(rng, 5, 7, 0, 1), _object(rng, 2, 2, 2, 0)],
        ),
    ]
    return PredictionSet.from_frames(frames, method="test-method", split="real_test", epoch=3)


def _assert_same(a: PredictionSet, b: PredictionSet) -> None:
    assert list(a.frames) == list(b.frames)
    for fa, fb in zip(a.frames.values(), b.frames.values()):
        assert fa.frame_id == fb.frame_id and len(fa.objects) == len(fb.objects)
        for oa, ob in zip(fa.objects, fb.objects):
            assert (oa.class_id, oa.score, oa.scale) == (ob.class_id, ob.score, ob.scale)
            for key in ("rotation", "translation", "size", "points", "points_canonical"):
                np.testing.assert_array_equal(getattr(oa, key), getattr(ob, key))
                assert getattr(oa, key).dtype == getattr(ob, key).dtype
            for key in ("poses", "widths", "scores"):
                np.testing.assert_array_equal(getattr(oa.grasps, key), getattr(ob.grasps, key))


def test_round_trip_is_exact_and_meta_is_kept(tmp_path):
    ps = _set()
    path = ps.save(tmp_path / "preds.npz")
    back = PredictionSet.load(path)
    _assert_same(ps, back)
    assert back.meta["method"] == "test-method" and back.meta["epoch"] == 3
    assert back.meta["kind"] == KIND and back.meta["format_version"] == FORMAT_VERSION
    assert {"time_utc", "scenegrasp_version"} <= set(back.meta["created"])
    assert back.frames["real_test/scene_1/0001"].objects == []
    assert len(back.frames["real_test/scene_1/0000"].grasps()) == 3
    # a loaded set saves again to the same content; the file has no temp leftovers
    back.save(tmp_path / "again.npz", compress=True)
    _assert_same(ps, PredictionSet.load(tmp_path / "again.npz"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.npz", "preds.npz"]
    with np.load(path, allow_pickle=False) as npz:  # documented dtypes
        assert npz["grasp_poses"].dtype == np.float32 and npz["rotation"].dtype == np.float64
        assert npz["object_frame"].tolist() == [0, 0, 2, 2, 2]


def test_round_trip_of_sets_without_points_grasps_or_objects(tmp_path):
    rng = np.random.default_rng(1)
    bare = PredictionSet.from_frames(
        [FramePrediction("a", [_object(rng, 4, 0, 0, 0)]), FramePrediction("b")], method="m"
    )
    _assert_same(bare, PredictionSet.load(bare.save(tmp_path / "bare.npz")))
    empty = PredictionSet.from_frames([], method="m")
    assert len(PredictionSet.load(empty.save(tmp_path / "empty.npz"))) == 0


def test_error_type_is_a_user_error():
    assert issubclass(PredictionFormatError, ScenegraspError)
    assert issubclass(PredictionFormatError, ValueError)


def _rewrite(src: Path, dst: Path, **changes) -> Path:
    """Copy a predictions file with some arrays replaced (``None`` drops one)."""
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays)
    return dst


@pytest.fixture
def good(tmp_path) -> Path:
    return _set().save(tmp_path / "good.npz")


def _meta(good: Path, **changes) -> np.ndarray:
    with np.load(good, allow_pickle=False) as npz:
        meta = json.loads(str(npz["meta"]))
    meta.update(changes)
    return np.array(json.dumps(meta))


def test_wrong_kind_or_version_names_the_file(good, tmp_path):
    bad = _rewrite(good, tmp_path / "kind.npz", meta=_meta(good, kind="something.else"))
    with pytest.raises(
        PredictionFormatError,
        match=r"kind.npz: not a scenegrasp predictions file.*'something.else'",
    ):
        PredictionSet.load(bad)
    bad = _rewrite(good, tmp_path / "ver.npz", meta=_meta(good, format_version=7))
    with pytest.raises(
        PredictionFormatError, match=r"ver.npz: predictions format version 7, .*version 1"
    ):
        PredictionSet.load(bad)
    with pytest.raises(PredictionFormatError, match="no 'meta'"):
        PredictionSet.load(_rewrite(good, tmp_path / "nometa.npz", meta=None))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(PredictionFormatError, match=r"junk\.npz: not a readable"):
        PredictionSet.load(tmp_path / "junk.npz")
    with pytest.raises(PredictionFormatError, match="no such predictions file"):
        PredictionSet.load(tmp_path / "absent.npz")


def test_wrong_shapes_and_inconsistent_indices(good, tmp_path):
    with np.load(good) as npz:
        a = {k: npz[k] for k in npz.files}
    cases = {
        "rotation": (
            dict(rotation=a["rotation"][:, :, :2]),
            r"'rotation' must have shape \(O, 3, 3\)",
        ),
        "rows": (dict(score=a["score"][:-1]), r"'score' has 4 rows but 'object_frame' has 5"),
        "missing": (dict(grasp_widths=None), r"missing arrays \['grasp_widths'\]"),
        "dtype": (
            dict(class_id=a["class_id"].astype(float)),
            r"'class_id' must be of dtype kind 'i'",
        ),
        "range": (
            dict(object_frame=a["object_frame"] + 3),
            r"'object_frame' has indices outside 0..2",
        ),
        "order": (
            dict(grasp_object=a["grasp_object"][::-1].copy()),
            "'grasp_object' must be non-decreasing",
        ),
        "dup": (dict(frame_ids=np.array(["a", "a", "b"])), r"duplicate frame ids \['a'\]"),
    }
    for name, (change, message) in cases.items():
        bad = _rewrite(good, tmp_path / f"{name}.npz", **change)
        with pytest.raises(PredictionFormatError, match=f"{name}.npz: {message}"):
            PredictionSet.load(bad)


def _with(good: Path, tmp_path: Path, key: str, index, value) -> Path:
    with np.load(good) as npz:
        arr = npz[key].copy()
    arr[index] = value
    return _rewrite(good, tmp_path / f"{key}.npz", **{key: arr})


# object 3 of the file is frame 'real_test/scene_2/0000', object 1 (a laptop; no name once its
# class id is the bad value)
WHERE = r"frame 'real_test/scene_2/0000', object 1( \(laptop\))?"


@pytest.mark.parametrize(
    ("key", "index", "value", "message"),
    [
        ("rotation", (3, 0, 1), np.nan, "rotation has NaN or inf"),
        ("translation", (3, 2), np.inf, "translation has NaN or inf"),
        ("scale", 3, np.nan, "scale has NaN or inf"),
        ("score", 3, np.nan, "score has NaN or inf"),
        ("size", (3, 0), np.nan, "size has NaN or inf"),
        ("score", 3, 1.5, r"score 1.5 is outside \[0, 1\]"),
        ("scale", 3, -0.2, "scale must be > 0"),
        ("size", (3, 1), 0.0, "size must be 3 positive extents"),
        ("class_id", 3, 7, "unknown class id 7"),
        ("points", (9, 0), np.nan, "points has NaN or inf"),  # object 3's points are rows 9..15
    ],
)
def test_bad_values_name_the_frame_and_object(good, tmp_path, key, index, value, message):
    bad = _with(good, tmp_path, key, index, value)
    with pytest.raises(PredictionFormatError, match=f"{bad.name}: {WHERE}: {message}"):
        PredictionSet.load(bad)


def test_distractor_class_is_rejected(good, tmp_path):
    bad = _with(good, tmp_path, "class_id", 0, 0)
    with pytest.raises(
        PredictionFormatError,
        match=r"frame 'real_test/scene_1/0000', object 0: unknown class id 0 .*distractors",
    ):
        PredictionSet.load(bad)


def test_rotation_tolerance_and_reflections(good, tmp_path):
    with np.load(good) as npz:
        R = npz["rotation"].copy()
    ok = R.copy()
    ok[3] *= 1 + 4e-5  # within 1e-4
    PredictionSet.load(_rewrite(good, tmp_path / "ok.npz", rotation=ok))
    for name, R_bad in (("scaled", R[3] * 1.001), ("reflected", -R[3])):
        arr = R.copy()
        arr[3] = R_bad
        bad = _rewrite(good, tmp_path / f"{name}.npz", rotation=arr)
        with pytest.raises(
            PredictionFormatError, match=f"{WHERE}: rotation is not orthonormal with det"
        ):
            PredictionSet.load(bad)


@pytest.mark.parametrize(
    ("key", "index", "value", "message"),
    [
        ("grasp_poses", (4, 0, 3), np.nan, "grasp pose has NaN or inf"),
        ("grasp_widths", 4, np.inf, "grasp width has NaN or inf"),
        ("grasp_scores", 4, np.nan, "grasp score has NaN or inf"),
        ("grasp_scores", 4, -0.1, r"grasp score -0.1 is outside \[0, 1\]"),
        ("grasp_widths", 4, -0.01, "grasp width -0.01 is negative"),
        ("grasp_poses", (4, 0, 0), 3.0, "grasp pose is not rigid"),
        ("grasp_poses", (4, 3, 0), 1.0, "grasp pose is not rigid"),
    ],
)
def test_bad_grasps_name_the_frame_object_and_grasp(good, tmp_path, key, index, value, message):
    # grasps 3, 4 belong to object 2 = frame 'real_test/scene_2/0000', object 0 (camera)
    bad = _with(good, tmp_path, key, index, value)
    where = r"frame 'real_test/scene_2/0000', object 0 \(camera\), grasp 1"
    with pytest.raises(PredictionFormatError, match=f"{bad.name}: {where}: {message}"):
        PredictionSet.load(bad)


def test_save_refuses_bad_sets(tmp_path):
    ps = _set()
    ps.frames["real_test/scene_1/0000"].objects[1].score = float("nan")
    with pytest.raises(
        PredictionFormatError,
        match=r"frame 'real_test/scene_1/0000', object 1 \(bottle\): score has NaN",
    ):
        ps.save(tmp_path / "x.npz")
    assert not list(tmp_path.iterdir())  # nothing written, no temp file left
    with pytest.raises(PredictionFormatError, match=r"meta\['method'\]"):
        PredictionSet(dict(_set().frames), {}).save(tmp_path / "x.npz")
    with pytest.raises(PredictionFormatError, match="JSON"):
        PredictionSet(dict(_set().frames), {"method": "m", "bad": object()}).save(
            tmp_path / "x.npz"
        )
    with pytest.raises(PredictionFormatError, match="rotation must have shape"):
        PredictedObject(1, 0.5, np.eye(4), np.zeros(3), 0.2, np.ones(3))
    with pytest.raises(PredictionFormatError, match="given twice"):
        PredictionSet.from_frames([FramePrediction("a"), FramePrediction("a")], method="m")


def test_validate_objects_names_the_frame():
    obj = PredictedObject(3, 0.5, np.eye(3), np.zeros(3), 0.2, np.ones(3))
    validate_objects("f/1", [obj])
    obj.translation[1] = np.nan
    with pytest.raises(
        PredictionFormatError, match=r"frame 'f/1', object 0 \(camera\): translation"
    ):
        validate_objects("f/1", [obj])


def test_missing_and_extra_frames():
    ps = _set()
    gt = ["real_test/scene_1/0000", "real_test/scene_1/0001", "real_test/scene_3/0000"]
    assert missing_frames(ps, gt) == ["real_test/scene_3/0000"]
    assert extra_frames(ps, gt) == ["real_test/scene_2/0000"]
    with pytest.raises(
        PredictionFormatError,
        match=r"1 predicted frame\(s\) of 'test-method' are not in the ground truth: 'real_test/scene_2/0000'",
    ):
        align_frames(ps, gt)
    aligned = align_frames(ps, [*gt, "real_test/scene_2/0000"])
    assert aligned[2] is None and aligned[3] is ps.frames["real_test/scene_2/0000"]
