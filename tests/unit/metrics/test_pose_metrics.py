"""NOCS pose/detection mAP: IoU against Monte-Carlo volumes and the public NOCS code, symmetry,
pose errors, AP worked out by hand, GT = 100, monotone degradation, DDP equality."""

from __future__ import annotations

import itertools
import math
import socket

import numpy as np
import pytest

from scenegrasp.metrics.pose_map import (
    METRIC_KEYS,
    GTFrame,
    GTObject,
    PoseEvalConfig,
    average_precision,
    box_corners,
    iou_3d,
    rotation_error_deg,
    translation_error_cm,
)
from scenegrasp.metrics.pose_metric import PoseMAP, evaluate_pose, scalar_metrics
from scenegrasp.objects.categories import CATEGORIES
from scenegrasp.predictions import (
    FramePrediction,
    PredictedObject,
    PredictionFormatError,
    PredictionSet,
)

CAMERA = CATEGORIES["camera"].nocs_id
BOTTLE = CATEGORIES["bottle"].nocs_id
MUG = CATEGORIES["mug"].nocs_id


def _rot(axis, deg: float) -> np.ndarray:
    """Rotation about a (not necessarily unit) axis by ``deg`` degrees (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.deg2rad(deg)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def _random_rot(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _mc_iou(box_a, box_b, rng, n=200_000) -> float:
    """Monte-Carlo IoU: uniform samples in the bounding box of both boxes' corners."""
    corners = np.vstack([box_corners(*box_a), box_corners(*box_b)])
    lo, hi = corners.min(0), corners.max(0)
    p = rng.uniform(lo, hi, size=(n, 3))

    def inside(box):
        ext, R, t = box
        return np.all(np.abs((p - t) @ R) <= np.asarray(ext) / 2, axis=1)

    ia, ib = inside(box_a), inside(box_b)
    return (ia & ib).sum() / (ia | ib).sum()


# ---------------------------------------------------------------------------------------------
# IoU


def test_iou_matches_monte_carlo_on_random_oriented_pairs():
    rng = np.random.default_rng(7)
    for _ in range(6):
        a = (rng.uniform(0.05, 0.3, 3), _random_rot(rng), rng.normal(0, 0.02, 3))
        b = (rng.uniform(0.05, 0.3, 3), _random_rot(rng), rng.normal(0, 0.02, 3))
        exact = iou_3d(a, b, symmetric=False)
        assert exact > 0.05
        assert exact == pytest.approx(_mc_iou(a, b, rng), abs=0.01)


def test_iou_identical_disjoint_contained_and_axis_aligned():
    rng = np.random.default_rng(0)
    R, t = _random_rot(rng), np.array([0.1, -0.2, 0.9])
    ext = np.array([0.2, 0.1, 0.3])
    assert iou_3d((ext, R, t), (ext, R, t), symmetric=False) == pytest.approx(1.0, abs=1e-9)
    assert iou_3d((ext, R, t), (ext, R, t), symmetric=True) == pytest.approx(1.0, abs=1e-9)
    assert iou_3d((ext, R, t), (ext, R, t + np.array([0.5, 0, 0])), symmetric=False) == 0.0
    # touching boxes: zero volume
    I3 = np.eye(3)
    assert iou_3d(
        (np.ones(3), I3, np.zeros(3)), (np.ones(3), I3, [1.0, 0, 0]), symmetric=False
    ) == (pytest.approx(0.0, abs=1e-9))
    # axis-aligned: overlap 1 x 0.75 x 1 of volumes 2 and 3
    a = (np.array([2.0, 1.0, 1.0]), I3, np.zeros(3))
    b = (np.array([1.0, 1.0, 3.0]), I3, np.array([0.5, 0.25, 0.0]))
    assert iou_3d(a, b, symmetric=False) == pytest.approx(0.75 / (2 + 3 - 0.75), abs=1e-12)
    # the same pair moved rigidly together keeps its IoU
    Q, s = _random_rot(rng), np.array([0.3, 0.1, 1.0])
    moved = [(e, Q @ r, Q @ c + s) for e, r, c in (a, b)]
    assert iou_3d(*moved, symmetric=False) == pytest.approx(0.75 / 4.25, abs=1e-9)
    # one box inside the other, rotated
    inner = (np.array([0.2, 0.2, 0.2]), _rot([1, 2, 3], 30), np.zeros(3))
    outer = (np.ones(3), I3, np.zeros(3))
    assert iou_3d(inner, outer, symmetric=False) == pytest.approx(0.008, abs=1e-12)


def _nocs_legacy_iou(ext1, R1, t1, ext2, R2, t2) -> float:
    """The public NOCS ``asymmetric_3d_iou`` transcribed: (3, 8) corners, reductions on axis 0."""

    def get_3d_bbox(s):
        return np.array([[s[0] / 2, +s[1] / 2, s[2] / 2], [s[0] / 2, +s[1] / 2, -s[2] / 2],
                         [-s[0] / 2, +s[1] / 2, s[2] / 2], [-s[0] / 2, +s[1] / 2, -s[2] / 2],
                         [+s[0] / 2, -s[1] / 2, s[2] / 2], [+s[0] / 2, -s[1] / 2, -s[2] / 2],
                         [-s[0] / 2, -s[1] / 2, s[2] / 2], [-s[0] / 2, -s[1] / 2, -s[2] / 2]]).T  # fmt: skip

    def transform(coords, RT):
        homo = np.vstack([coords, np.ones((1, coords.shape[1]))])
        new = RT @ homo
        return new[:3, :] / new[3, :]

    def rt(R, t):
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = R, t
        return out

    b1 = transform(get_3d_bbox(ext1), rt(R1, t1))
    b2 = transform(get_3d_bbox(ext2), rt(R2, t2))
    max1, min1 = np.amax(b1, axis=0), np.amin(b1, axis=0)
    max2, min2 = np.amax(b2, axis=0), np.amin(b2, axis=0)
    omin, omax = np.maximum(min1, min2), np.minimum(max1, max2)
    inter = 0 if np.amin(omax - omin) < 0 else np.prod(omax - omin)
    union = np.prod(max1 - min1) + np.prod(max2 - min2) - inter
    return inter / union


def test_legacy_iou_reproduces_nocs_and_differs_from_the_exact_iou():
    # the same box turned by 45 degrees about y, same centre
    ext1, R1, t1 = np.array([0.2, 0.1, 0.1]), _rot([0, 1, 0], 45), np.array([0.1, 0.0, 1.0])
    ext2, R2, t2 = ext1, np.eye(3), t1
    legacy = iou_3d((ext1, R1, t1), (ext2, R2, t2), symmetric=False, legacy=True)
    exact = iou_3d((ext1, R1, t1), (ext2, R2, t2), symmetric=False)
    assert legacy == pytest.approx(_nocs_legacy_iou(ext1, R1, t1, ext2, R2, t2), rel=1e-12)
    assert exact == pytest.approx(
        _mc_iou((ext1, R1, t1), (ext2, R2, t2), np.random.default_rng(1)), abs=0.01
    )
    assert abs(legacy - exact) > 0.05
    # symmetric legacy: the best of NOCS's 20 turns of the prediction about its y axis
    turns = [R1 @ _rot([0, 1, 0], 18 * i) for i in range(20)]
    best = max(_nocs_legacy_iou(ext1, Ri, t1, ext2, R2, t2) for Ri in turns)
    assert iou_3d((ext1, R1, t1), (ext2, R2, t2), symmetric=True, legacy=True) == pytest.approx(
        best
    )


def test_symmetric_iou_ignores_rotation_about_y_but_camera_does_not():
    rng = np.random.default_rng(3)
    R_gt, t = _random_rot(rng), np.array([0.0, 0.1, 0.7])
    for ext in (np.array([0.08, 0.25, 0.08]), np.array([0.08, 0.25, 0.15])):
        R_pred = R_gt @ _rot([0, 1, 0], 37)  # turned about its own y axis
        # off the 5-degree grid; the 6-level refinement gets within 0.08 deg: IoU > 0.995
        assert iou_3d((ext, R_pred, t), (ext, R_gt, t), symmetric=True) > 0.995
        assert iou_3d((ext, R_pred, t), (ext, R_gt, t), symmetric=False) < 0.9
    # a tilt of the y axis is not forgiven
    R_tilt = R_gt @ _rot([1, 0, 0], 37)
    ext = np.array([0.08, 0.25, 0.08])
    assert iou_3d((ext, R_tilt, t), (ext, R_gt, t), symmetric=True) < 0.8


# ---------------------------------------------------------------------------------------------
# Pose errors


def test_rotation_and_translation_errors():
    rng = np.random.default_rng(5)
    R_gt = _random_rot(rng)
    axis = rng.normal(size=3)
    assert rotation_error_deg(_rot(axis, 17) @ R_gt, R_gt) == pytest.approx(17.0, abs=1e-9)
    assert rotation_error_deg(R_gt @ _rot(axis, 179.5), R_gt) == pytest.approx(179.5, abs=1e-6)
    assert rotation_error_deg(R_gt, R_gt) == pytest.approx(0.0, abs=1e-12)
    # symmetric: a turn about the object's own y axis is free, a tilt of y is not
    assert rotation_error_deg(R_gt @ _rot([0, 1, 0], 70), R_gt, True) == pytest.approx(
        0.0, abs=1e-9
    )
    assert rotation_error_deg(R_gt @ _rot([0, 1, 0], 70), R_gt, False) == pytest.approx(70.0)
    tilted = R_gt @ _rot([1, 0, 0], 10) @ _rot([0, 1, 0], 50)
    assert rotation_error_deg(tilted, R_gt, True) == pytest.approx(10.0, abs=1e-9)
    both = rotation_error_deg(np.stack([tilted, R_gt]), R_gt, np.array([True, False]))
    assert both == pytest.approx([10.0, 0.0], abs=1e-9)
    assert translation_error_cm([0.1, 0.2, 0.3], [0.1, 0.23, 0.34]) == pytest.approx(5.0)


# ---------------------------------------------------------------------------------------------
# AP


def test_average_precision_by_hand():
    # 3 GT; ranked predictions TP, FP, TP, FP.
    # precision 1, 1/2, 2/3, 1/2; recall 1/3, 1/3, 2/3, 2/3; padded (0, ..., 0) / (0, ..., 1).
    # monotone precision: 1, 1, 2/3, 2/3, 1/2, 0 -> AP = 1/3 * 1 + 1/3 * 2/3 + 1/3 * 0 = 5/9
    ap = average_precision(np.array([[1], [0], [1], [0]], bool), 3)
    assert ap == pytest.approx([5 / 9])
    # FP, TP, FP, TP, TP with 3 GT: precision 0, 1/2, 1/3, 1/2, 3/5 at recall 0, 1/3, 1/3, 2/3, 1.
    # Interpolation lifts every TP's precision to 3/5 (the best at any later recall):
    # AP = 3 x 1/3 x 3/5 = 0.6 (without it: 1/3 x (1/2 + 1/2 + 3/5) = 0.533)
    ap = average_precision(np.array([0, 1, 0, 1, 1], bool), 3)
    assert ap == pytest.approx([0.6])
    # two thresholds at once; none matched -> 0; all matched, all found -> 1
    ap = average_precision(np.array([[0, 1], [0, 1]], bool), 2)
    assert ap == pytest.approx([0.0, 1.0])
    # FP, TP with 1 GT: precision 0, 1/2 -> monotone 1/2 -> AP 1/2
    assert average_precision(np.array([0, 1], bool), 1) == pytest.approx([0.5])
    assert average_precision(np.zeros((0, 3), bool), 4) == pytest.approx([0.0, 0.0, 0.0])


def _obj(cid, R, t, scale, size, score=1.0) -> PredictedObject:
    return PredictedObject(cid, score, R, t, scale, size)


def test_end_to_end_ap_of_hand_made_detections():
    """3 GT cameras, 4 predictions (scores .9 .8 .7 .6): copy of GT0, one far from everything,
    copy of GT1, a second copy of GT0 (GT0 already taken) -> TP, FP, TP, FP -> AP 5/9 at every
    IoU threshold below 1. The pose metrics only see the two IoU-0.1 matches (NOCS): 100."""
    size = np.array([0.6, 0.5, 0.62])
    Rs = [_rot([0, 1, 0], a) for a in (0, 40, 80)]
    ts = [np.array([x, 0.0, 1.0]) for x in (-0.4, 0.0, 0.4)]
    gt = GTFrame("f0", [GTObject(CAMERA, R, t, 0.25, size) for R, t in zip(Rs, ts)])
    pred = FramePrediction(
        "f0",
        [
            _obj(CAMERA, Rs[0], ts[0], 0.25, size, 0.9),
            _obj(CAMERA, Rs[0], ts[0] + [0, 1.0, 0], 0.25, size, 0.8),
            _obj(CAMERA, Rs[1], ts[1], 0.25, size, 0.7),
            _obj(CAMERA, Rs[0], ts[0], 0.25, size, 0.6),
        ],
    )
    res = evaluate_pose(PredictionSet.from_frames([pred], method="hand"), [gt])
    for key in ("iou25", "iou50", "iou75"):
        assert res[key] == pytest.approx(100 * 5 / 9)
        assert res[f"{key}/camera"] == pytest.approx(100 * 5 / 9)
    for key in METRIC_KEYS[3:]:
        assert res[key] == pytest.approx(100.0)
    assert res["classes"] == ["camera"]
    assert res["num_gt"]["camera"] == 3 and res["num_pred"]["camera"] == 4
    assert res["curves"]["iou"]["camera"][-1] == 0.0  # IoU > 1.0: nothing


# ---------------------------------------------------------------------------------------------
# Whole-protocol properties


def _scenes(n_frames: int, seed: int, min_scale: float = 0.15):
    """GT frames of every class (objects 0.5 m apart) incl. mugs with each handle flag and a
    distractor."""
    rng = np.random.default_rng(seed)
    cats = list(CATEGORIES.values())
    frames = []
    for f in range(n_frames):
        objs = []
        for k in range(5):
            cat = cats[(f + k) % len(cats)]
            size = rng.uniform(0.4, 1.0, 3)
            size /= np.linalg.norm(size)
            lo, hi = cat.scale_range
            scale = rng.uniform(max(lo, min_scale), max(hi, min_scale + 0.05))
            hv = (True, False, None)[(f + k) % 3] if cat.name == "mug" else None
            t = np.array([(k - 2) * 0.5, rng.uniform(-0.1, 0.1), rng.uniform(0.8, 1.2)])
            objs.append(GTObject(cat.nocs_id, _random_rot(rng), t, scale, size, hv))
        objs.append(GTObject(0, np.eye(3), np.array([0.0, 0.6, 1.0]), 0.2, np.ones(3) / 3**0.5))
        frames.append(GTFrame(f"scene/{f:04d}", objs))
    return frames


def _perturbed(frames, level: float, seed: int) -> PredictionSet:
    """Predictions = GT with noise ``level`` x (4 deg, 1.5 cm, 5 % scale); the same random
    directions and scores at every level (common random numbers)."""
    rng = np.random.default_rng(seed)
    out = []
    for fr in frames:
        objs = []
        for o in fr.objects:
            axis, ang = rng.normal(size=3), rng.normal(0, 4.0)
            dt, ds, score = rng.normal(0, 0.015, 3), rng.normal(0, 0.05), rng.uniform(0.2, 1.0)
            if o.class_id == 0:
                continue
            R = _rot(axis, level * ang) @ o.rotation
            objs.append(_obj(o.class_id, R, o.translation + level * dt,
                             o.scale * math.exp(level * ds), o.size, score))  # fmt: skip
        out.append(FramePrediction(fr.frame_id, objs))
    return PredictionSet.from_frames(out, method=f"noise-{level}")


def test_ground_truth_scores_100_everywhere():
    frames = _scenes(6, seed=1)
    res = evaluate_pose(_perturbed(frames, 0.0, seed=2), frames)
    assert sorted(res["classes"]) == sorted(CATEGORIES)
    for key in METRIC_KEYS:
        assert res[key] == pytest.approx(100.0), key
        for name in CATEGORIES:
            assert res[f"{key}/{name}"] == pytest.approx(100.0), (key, name)
    assert res["num_missing_frames"] == 0 and res["num_frames"] == 6
    legacy = evaluate_pose(_perturbed(frames, 0.0, seed=2), frames, PoseEvalConfig(legacy_iou=True))
    assert all(legacy[k] == pytest.approx(100.0) for k in METRIC_KEYS)


def test_perturbations_degrade_every_metric_monotonically():
    frames = _scenes(30, seed=4, min_scale=0.2)
    runs = [evaluate_pose(_perturbed(frames, lvl, seed=9), frames) for lvl in (0.0, 1.0, 2.0, 3.0)]
    for key in METRIC_KEYS:
        values = [r[key] for r in runs]
        assert all(b <= a + 1e-9 for a, b in itertools.pairwise(values)), (key, values)
        assert values[-1] < values[0], (key, values)


def test_mug_symmetry_follows_the_gt_handle_flag():
    size = np.array([0.5, 0.6, 0.62])
    R, t = _rot([1, 2, 0], 20), np.array([0.0, 0.0, 1.0])
    turned = R @ _rot([0, 1, 0], 90)
    for handle, expected in ((False, 100.0), (True, 0.0), (None, 0.0)):
        gt = GTFrame("m", [GTObject(MUG, R, t, 0.2, size, handle)])
        ps = PredictionSet.from_frames([FramePrediction("m", [_obj(MUG, turned, t, 0.2, size)])],
                                       method="m")  # fmt: skip
        res = evaluate_pose(ps, [gt])
        assert res["10deg2cm/mug"] == pytest.approx(expected), handle


def test_missing_frames_count_as_misses_and_extra_frames_are_an_error():
    frames = _scenes(4, seed=6)
    full = _perturbed(frames, 0.0, seed=1)
    partial = PredictionSet({k: v for k, v in list(full.frames.items())[1:]}, dict(full.meta))
    res = evaluate_pose(partial, frames)
    assert res["num_missing_frames"] == 1 and res["missing_frames"] == ["scene/0000"]
    assert res["iou50"] < 100.0  # the missing frame's objects are misses
    extra = PredictionSet({**full.frames, "other/1": FramePrediction("other/1")}, dict(full.meta))
    with pytest.raises(PredictionFormatError, match="other/1"):
        evaluate_pose(extra, frames)


def test_update_checks_predictions_and_batching_does_not_matter():
    frames = _scenes(5, seed=8)
    preds = list(_perturbed(frames, 1.0, seed=3).frames.values())
    one = PoseMAP()
    one.update(preds, frames)
    split = PoseMAP()
    split.update(preds[:2], frames[:2])
    split.update(preds[2:], frames[2:])
    a, b = one.compute(), split.compute()
    assert scalar_metrics(a) == scalar_metrics(b)
    assert a["curves"] == b["curves"]
    bad = FramePrediction(
        preds[0].frame_id, [_obj(CAMERA, 2 * np.eye(3), np.zeros(3), 0.2, np.ones(3))]
    )
    with pytest.raises(PredictionFormatError, match=r"frame 'scene/0000', object 0 .*orthonormal"):
        PoseMAP().update([bad], frames[:1])
    with pytest.raises(PredictionFormatError, match="given for GT frame"):
        PoseMAP().update([preds[1]], frames[:1])


def test_nocs_frames_are_ground_truth_too():
    from scenegrasp.nocs.frame import NocsFrame, NocsInstance

    gt = _scenes(1, seed=2)[0]
    insts = [
        NocsInstance(
            k + 1,
            o.class_id,
            f"m{k}",
            None,
            o.rotation,
            o.translation,
            o.scale,
            o.size,
            o.handle_visible,
        )
        for k, o in enumerate(gt.objects)
    ]
    h = w = 4
    frame = NocsFrame(np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.float32),
                      np.full((h, w), 255, np.uint8), None, np.eye(3), insts, frame_id=gt.frame_id)  # fmt: skip
    preds = _perturbed([gt], 1.0, seed=5)
    assert scalar_metrics(evaluate_pose(preds, [frame])) == scalar_metrics(
        evaluate_pose(preds, [gt])
    )
    insts.append(NocsInstance(99, CAMERA, "unposed"))
    with pytest.raises(ValueError, match="no pose or size"):
        evaluate_pose(preds, [frame])


# ---------------------------------------------------------------------------------------------
# DDP


def _ddp_worker(rank: int, world: int, port: int, queue) -> None:
    import torch.distributed as dist

    dist.init_process_group(
        "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world
    )
    try:
        frames = _scenes(7, seed=11)
        preds = _tied(list(_perturbed(frames, 1.5, seed=12).frames.values()))
        half = slice(0, 3) if rank == 0 else slice(3, 7)  # uneven on purpose
        metric = PoseMAP()
        metric.update(preds[half], frames[half], frame_indices=range(7)[half])
        res = metric.compute()
        queue.put((rank, {**scalar_metrics(res), "curves": res["curves"]}))
    finally:
        dist.destroy_process_group()


def _tied(preds: list[FramePrediction]) -> list[FramePrediction]:
    """Round the scores to one decimal: ties across frames test the tie-break."""
    for f in preds:
        for o in f.objects:
            o.score = round(o.score, 1)
    return preds


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_ddp_gloo_two_processes_match_one_process():
    import torch.multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    mp.start_processes(_ddp_worker, args=(2, _free_port(), queue), nprocs=2, start_method="spawn")
    got = dict(queue.get(timeout=60) for _ in range(2))
    frames = _scenes(7, seed=11)
    ref = PoseMAP()
    ref.update(_tied(list(_perturbed(frames, 1.5, seed=12).frames.values())), frames)
    want = ref.compute()
    for rank in (0, 1):
        assert got[rank]["curves"] == want["curves"]
        for key, value in scalar_metrics(want).items():
            assert got[rank][key] == pytest.approx(value, nan_ok=True), (rank, key)
    assert 0 < want["iou50"] < 100


def test_a_prediction_of_a_class_absent_from_the_frame_is_a_false_positive():
    """Frame 0 holds a camera and a (wrong) mug prediction; frame 1 holds the mug. The stray mug
    in frame 0 must not crash the matching and counts as a false positive of the mug class."""
    size = np.array([0.6, 0.5, 0.62])
    R, t = np.eye(3), np.array([0.0, 0.0, 1.0])
    mug = CATEGORIES["mug"].nocs_id
    gts = [GTFrame("f0", [GTObject(CAMERA, R, t, 0.25, size)]),
           GTFrame("f1", [GTObject(mug, R, t, 0.25, size, handle_visible=True)])]  # fmt: skip
    preds = [FramePrediction("f0", [_obj(CAMERA, R, t, 0.25, size, 0.9),
                                    _obj(mug, R, t + np.array([0.3, 0, 0]), 0.25, size, 0.95)]),
             FramePrediction("f1", [_obj(mug, R, t, 0.25, size, 0.5)])]  # fmt: skip
    res = evaluate_pose(PredictionSet.from_frames(preds, method="stray"), gts)
    assert res["iou50/camera"] == pytest.approx(100.0)
    assert res["iou50/mug"] == pytest.approx(50.0)  # FP ranked first, then the TP: AP 1/2
