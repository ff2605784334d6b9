"""The predictor and ``scenegrasp predict`` on tiny trained checkpoints.

Module fixtures make a tiny stage-1 checkpoint (``experiment=stage1_tiny`` on the session's
tiny object set, 1 epoch) and a tiny stage-2 one (``experiment=stage2_tiny`` on a tiny scene
root at 160x128, 1 epoch, naming the stage-1 checkpoint). The untrained network's heatmap is
weak, so the tests use ``heatmap_threshold=0.0``: every local maximum is a detection.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from scenegrasp import cli
from scenegrasp.config import compose_config
from scenegrasp.inference.overlay import build_scene, draw_overlay
from scenegrasp.inference.predictor import (
    InputError,
    Predictor,
    TrainingCamera,
    prepare_depth,
    training_camera_from_checkpoint,
)
from scenegrasp.models.shape_grasp_module import CHECKPOINT_KEY
from scenegrasp.predictions import PredictionSet
from scenegrasp.tasks.predict import run_predict

LOW = {"heatmap_threshold": 0.0, "min_distance": 4, "max_peaks": 6, "gs_threshold": 0.0}

pytestmark = pytest.mark.usefixtures("clean_run_env")


@pytest.fixture
def predictor(tiny_predictor) -> Predictor:
    return tiny_predictor


@pytest.fixture
def frame(tiny_frame):
    return tiny_frame


def _check_objects(objects, shape) -> None:
    assert objects, "the low threshold should give detections"
    scores = [o.score for o in objects]
    assert scores == sorted(scores, reverse=True)
    for o in objects:
        assert 1 <= o.class_id <= 6 and 0.0 <= o.score <= 1.0 and o.scale > 0
        assert np.allclose(o.rotation @ o.rotation.T, np.eye(3), atol=1e-5)
        assert np.linalg.det(o.rotation) == pytest.approx(1.0, abs=1e-5)
        n = len(o.points)
        assert n > 0 and o.points.shape == o.points_canonical.shape == (n, 3)
        assert o.point_grasp_success.shape == (n,)
        assert np.isfinite(o.points).all() and np.isfinite(o.translation).all()
        expected = o.translation + o.scale * o.points_canonical @ o.rotation.T
        assert np.allclose(o.points, expected, atol=1e-4)
        g = len(o.grasp_poses)
        assert o.grasp_poses.shape == (g, 4, 4) and o.grasp_widths.shape == o.grasp_scores.shape
        assert np.all(np.diff(o.grasp_scores) <= 0)
        assert o.size.shape == (3,) and (o.size > 0).all()
        u, v = o.peak_uv
        assert 0 <= u < shape[1] and 0 <= v < shape[0]


def test_command_is_registered():
    rows = [c for c in cli.COMMANDS if c.words == "predict"]
    assert rows and rows[0].task == "scenegrasp.tasks.predict:run_predict"


def test_predict_returns_well_formed_objects(predictor, frame):
    assert predictor.train_camera is not None  # read from the training root's manifest
    assert predictor.train_camera.height == 128 and predictor.train_camera.width == 160
    objects = predictor.predict(frame.color, frame.depth, frame.intrinsics)
    _check_objects(objects, frame.depth.shape)
    assert len(objects) <= LOW["max_peaks"]


def test_objects_convert_to_the_evaluation_format(predictor, frame, tmp_path):
    from scenegrasp.inference import to_frame_prediction

    objects = predictor.predict(frame.color, frame.depth, frame.intrinsics)
    fp = to_frame_prediction("test/00000/0000", objects)
    path = PredictionSet.from_frames([fp], method="scenegrasp").save(tmp_path / "p.npz")
    back = PredictionSet.load(path).frames["test/00000/0000"]
    assert len(back.objects) == len(objects)
    assert np.allclose(back.objects[0].translation, objects[0].translation)
    assert len(back.grasps()) == sum(len(o.grasp_poses) for o in objects)


def test_depth_units(predictor, frame):
    mm = np.round(frame.depth * 1000).astype(np.uint16)
    a = predictor.predict(frame.color, mm, frame.intrinsics)
    b = predictor.predict(frame.color, mm.astype(np.float32) / 1000, frame.intrinsics)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.allclose(x.translation, y.translation, atol=1e-5)
    with pytest.raises(InputError, match="millimetres"):
        predictor.predict(frame.color, mm.astype(np.float32), frame.intrinsics)
    assert prepare_depth(np.array([[1000, 0]], np.uint16)).tolist() == [[1.0, 0.0]]


def test_other_size_pads_and_keeps_pixels(checkpoints, frame):
    padded = Predictor.from_checkpoint(checkpoints["scene"], resample=False, **LOW)
    rgb, depth = frame.color[:100, :150], frame.depth[:100, :150]  # not multiples of 32
    objects = padded.predict(rgb, depth, frame.intrinsics)
    _check_objects(objects, (100, 150))
    outputs = padded.network_outputs(padded.prepare(rgb, depth, frame.intrinsics))
    assert outputs["heatmap"].shape[-2:] == (100, 150)
    assert outputs["pose"].shape[-2:] == (13, 19)
    unknown = Predictor(padded.net, padded.autoencoder, train_camera=None, **LOW)
    assert len(unknown.predict(rgb, depth, frame.intrinsics)) == len(objects)


def test_resampling_into_the_training_camera(predictor, frame):
    K = frame.intrinsics
    big_rgb = cv2.resize(frame.color, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    big_depth = cv2.resize(frame.depth, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    K2 = K.copy()
    K2[:2, :2] *= 2
    K2[:2, 2] = (K[:2, 2] + 0.5) * 2 - 0.5
    prepared = predictor.prepare(big_rgb, big_depth, K2)
    assert prepared.resampled and prepared.depth.shape == frame.depth.shape
    same = np.isclose(prepared.depth, frame.depth, atol=1e-6)
    assert same.mean() > 0.9
    objects = predictor.predict(big_rgb, big_depth, K2)
    _check_objects(objects, big_depth.shape)


def test_bad_inputs_raise_clear_errors(predictor, frame):
    rgb, depth, K = frame.color, frame.depth, frame.intrinsics
    with pytest.raises(InputError, match=r"rgb must have shape"):
        predictor.predict(rgb[..., 0], depth, K)
    with pytest.raises(InputError, match=r"rgb is .* but depth is"):
        predictor.predict(rgb[:64], depth, K)
    bad = depth.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        predictor.predict(rgb, bad, K)
    with pytest.raises(InputError, match=r"K must have shape \(3, 3\)"):
        predictor.predict(rgb, depth, K[:2])
    flipped = K.copy()
    flipped[0, 0] = -1
    with pytest.raises(InputError, match="positive focal"):
        predictor.predict(rgb, depth, flipped)


def test_overlay_and_scene(predictor, frame):
    objects = predictor.predict(frame.color, frame.depth, frame.intrinsics)
    img = draw_overlay(frame.color, frame.intrinsics, objects)
    assert img.shape == frame.color.shape and img.dtype == np.uint8
    assert (img != frame.color).any()
    scene = build_scene(frame.color, frame.depth, frame.intrinsics, objects)
    assert "observed" in scene.geometry and len(scene.export(file_type="glb")) > 0


def _predict_cfg(tmp_path: Path, *overrides: str):
    return compose_config("predict", list(overrides), output_dir=tmp_path / "run")


def test_predict_command_writes_four_files(checkpoints, tmp_path):
    out = tmp_path / "out"
    summary = run_predict(_predict_cfg(
        tmp_path, f"scene_checkpoint={checkpoints['scene']}",
        f"shape_checkpoint={checkpoints['shape']}", f"frame={checkpoints['frame']}",
        "heatmap_threshold=0.0", "gs_threshold=0.0", "max_peaks=3", f"out_dir={out}",
    ))  # fmt: skip
    for name in ("predictions.json", "predictions.npz", "overlay.png", "scene.glb"):
        assert (out / name).stat().st_size > 0, name
    on_disk = json.loads((out / "predictions.json").read_text())
    assert on_disk["num_objects"] == summary["num_objects"] > 0
    first = on_disk["objects"][0]
    assert {"category", "score", "rotation", "translation", "scale", "size", "n_points",
            "top_grasps"} <= set(first)  # fmt: skip
    ps = PredictionSet.load(out / "predictions.npz")
    assert list(ps.frames) == [summary["frame_id"]]


def test_predict_command_from_rgb_and_depth_files(checkpoints, frame, tmp_path):
    cv2.imwrite(str(tmp_path / "c.png"), frame.color[..., ::-1])
    np.save(tmp_path / "d.npy", frame.depth)
    K = frame.intrinsics
    summary = run_predict(_predict_cfg(
        tmp_path, f"scene_checkpoint={checkpoints['scene']}", f"rgb={tmp_path / 'c.png'}",
        f"depth={tmp_path / 'd.npy'}", f"intrinsics=[{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}]",
        "heatmap_threshold=0.0", "glb=false", f"out_dir={tmp_path / 'o'}",
    ))  # fmt: skip
    assert summary["frame_id"] == "c" and (tmp_path / "o" / "overlay.png").is_file()


def test_predict_command_names_missing_inputs(checkpoints, tmp_path):
    scene = f"scene_checkpoint={checkpoints['scene']}"
    with pytest.raises(InputError, match=r"rgb image not found: .*nope\.png"):
        run_predict(_predict_cfg(tmp_path, scene, f"rgb={tmp_path / 'nope.png'}",
                                 f"depth={tmp_path / 'd.npy'}", "intrinsics=[1,1,1,1]"))  # fmt: skip
    with pytest.raises(InputError, match=r"scene_checkpoint not found: .*missing\.ckpt"):
        run_predict(_predict_cfg(tmp_path, f"scene_checkpoint={tmp_path / 'missing.ckpt'}",
                                 f"frame={checkpoints['frame']}"))  # fmt: skip
    with pytest.raises(InputError, match=r"frame file color\.png not found"):
        run_predict(_predict_cfg(tmp_path, scene, f"frame={tmp_path / 'x' / '0000'}"))
    with pytest.raises(InputError, match="intrinsics"):
        run_predict(_predict_cfg(tmp_path, scene, "intrinsics=[1,2,3]",
                                 f"frame={checkpoints['frame']}"))  # fmt: skip


def test_checkpoint_carries_the_training_camera(checkpoints, frame):
    ckpt = torch.load(checkpoints["scene"], map_location="cpu", weights_only=True)
    saved = ckpt[CHECKPOINT_KEY]["train_camera"]
    assert (saved["height"], saved["width"]) == frame.depth.shape
    # the run config's data root is not needed: the camera comes from the checkpoint
    ckpt[CHECKPOINT_KEY]["run_config"]["data"]["root"] = "/nonexistent/root"
    camera = training_camera_from_checkpoint(ckpt)
    assert camera is not None and np.allclose(camera.K, frame.intrinsics)
    del ckpt[CHECKPOINT_KEY]["train_camera"]
    assert training_camera_from_checkpoint(ckpt) is None


def test_training_camera_from_mapping():
    cam = TrainingCamera.from_mapping({"fx": 2, "fy": 3, "cx": 1, "cy": 1, "width": 64,
                                       "height": 32})  # fmt: skip
    assert cam.K[1, 1] == 3 and (cam.height, cam.width) == (32, 64)


def test_predict_command_with_no_detections(checkpoints, tmp_path):
    out = tmp_path / "none"
    summary = run_predict(
        _predict_cfg(
            tmp_path,
            f"scene_checkpoint={checkpoints['scene']}",
            f"frame={checkpoints['frame']}",
            "heatmap_threshold=1.5",
            f"out_dir={out}",
        )
    )
    assert summary["num_objects"] == 0 and (out / "scene.glb").stat().st_size > 0
    assert len(PredictionSet.load(out / "predictions.npz").frames[summary["frame_id"]].objects) == 0


def test_predict_a_whole_split_then_evaluate_it(checkpoints, tmp_path):
    """predict root=... split=... writes one prediction set that `scenegrasp eval` scores."""
    from scenegrasp.evaluation.run import evaluate_split

    root = checkpoints["frame"].parents[2]
    out = tmp_path / "split"
    summary = run_predict(_predict_cfg(
        tmp_path, f"scene_checkpoint={checkpoints['scene']}",
        f"shape_checkpoint={checkpoints['shape']}", f"root={root}", "split=test",
        "heatmap_threshold=0.0", "gs_threshold=0.0", "max_peaks=3", f"out_dir={out}",
    ))  # fmt: skip
    ps = PredictionSet.load(out / "predictions.npz")
    assert len(ps) == summary["frames"] > 0 and summary["num_objects"] > 0
    result = evaluate_split(compose_config(
        "eval", [f"predictions={out / 'predictions.npz'}", f"root={root}", "split=test",
                 "shape.n_gt_points=128"], output_dir=tmp_path / "eval"))  # fmt: skip
    assert result["missing_frames"] == [] and result["frames"] == summary["frames"]
    assert 0.0 <= result["pose"]["iou25"] <= 100.0  # an untrained network: any honest number


def test_canonical_box_size_keeps_proportions_at_unit_diagonal():
    from scenegrasp.inference.results import canonical_box_size

    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (500, 3)) * np.array([0.3, 0.2, 0.1])
    size = canonical_box_size(points)
    assert np.linalg.norm(size) == pytest.approx(1.0)
    np.testing.assert_allclose(size / size[2], [3.0, 2.0, 1.0], rtol=0.05)
    np.testing.assert_allclose(canonical_box_size(np.zeros((0, 3))), np.full(3, 3**-0.5))
    assert (canonical_box_size(np.zeros((4, 3))) > 0).all()  # a degenerate shape stays valid
