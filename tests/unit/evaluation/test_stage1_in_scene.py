"""``scenegrasp eval predictions=stage1``: the ground truth with stage 1's shapes and grasps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.evaluation.run import evaluate_split
from scenegrasp.evaluation.stage1_in_scene import Stage1InScene, stage1_frame
from scenegrasp.gripper import grasp_params_from_pose
from scenegrasp.nocs.root import NocsRoot
from scenegrasp.tasks.embed_objects import run_embed_objects

pytestmark = pytest.mark.usefixtures("clean_run_env")


@pytest.fixture(scope="module")
def scene_root(make_scene_root) -> Path:
    return make_scene_root("stage1_scenes", "scenes.splits={train: 0, val: 0, test: 2}",
                           "scenes.config.layout.n_objects=[2,3]")  # fmt: skip


@pytest.fixture(scope="module")
def embeddings(checkpoints, scene_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stage1_embeddings") / "embeddings.npz"
    cfg = compose_config("embed_objects", [f"checkpoint={checkpoints['shape']}",
                                           f"root={scene_root}", f"out={out}"],
                         output_dir=out.parent / "run")  # fmt: skip
    run_embed_objects(cfg)
    return out


def _cfg(tmp_path, root, *overrides):
    return compose_config("eval", [f"root={root}", "split=test", "shape.n_gt_points=256",
                                   "predictions=stage1", *overrides],
                          output_dir=tmp_path / "run")  # fmt: skip


def test_objects_are_the_ground_truth_with_stage1_shapes_and_grasps(checkpoints, scene_root,
                                                                   embeddings):  # fmt: skip
    stage1 = Stage1InScene.load(str(checkpoints["shape"]), embeddings)
    frame = NocsRoot(str(scene_root), "test")[0]
    pred = stage1_frame(frame, stage1)
    gts = [i for i in frame.instances if i.class_id != 0 and i.has_pose]
    assert [o.class_id for o in pred.objects] == [g.class_id for g in gts] and gts
    for obj, gt in zip(pred.objects, gts, strict=True):
        np.testing.assert_allclose(obj.rotation, gt.rotation)
        np.testing.assert_allclose(obj.translation, gt.translation)
        assert obj.scale == pytest.approx(float(gt.scale))
        with torch.inference_mode():
            out = stage1.decoder.decode(torch.from_numpy(stage1.embeddings[gt.model_id])[None],
                                        torch.tensor([float(gt.scale)]),
                                        torch.tensor([gt.class_id]))  # fmt: skip
        canonical = out.points[0].double().numpy()
        np.testing.assert_allclose(obj.points_canonical, canonical, atol=1e-6)
        np.testing.assert_allclose(obj.points, gt.translation + gt.scale * canonical @ gt.rotation.T,
                                   atol=1e-6)  # fmt: skip
        # each grasp's contact is its decoded point, its closing direction the rotated baseline
        contact, _, baseline = grasp_params_from_pose(obj.grasps.poses, obj.grasps.widths)
        np.testing.assert_allclose(contact, obj.points, atol=1e-6)
        b = out.baseline[0].double().numpy() @ gt.rotation.T
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        np.testing.assert_allclose(baseline, b, atol=1e-5)
        np.testing.assert_allclose(obj.grasps.scores, out.grasp_prob[0].double().numpy(),
                                   atol=1e-6)  # fmt: skip


def test_grasp_filter_keeps_the_grasps_whose_hand_clears_the_depth(checkpoints, scene_root,
                                                                   embeddings):  # fmt: skip
    from scenegrasp.inference.grasp_filter import GraspFilterConfig, free_of_points, observed_cloud

    stage1 = Stage1InScene.load(str(checkpoints["shape"]), embeddings)
    frame = NocsRoot(str(scene_root), "test")[0]
    cfg = GraspFilterConfig(mode="depth")
    everything, filtered = stage1_frame(frame, stage1), stage1_frame(frame, stage1, 1, cfg)
    scene = observed_cloud(frame.depth, frame.intrinsics, cfg)
    dropped = 0
    for whole, kept in zip(everything.objects, filtered.objects, strict=True):
        free = free_of_points(whole.grasps.poses, whole.grasps.widths, scene, cfg)
        np.testing.assert_allclose(kept.grasps.poses, whole.grasps.poses[free])
        np.testing.assert_allclose(kept.grasps.scores, whole.grasps.scores[free])
        np.testing.assert_allclose(kept.points, whole.points)  # shapes are not touched
        dropped += int((~free).sum())
    assert dropped > 0  # decoded points on the table side reach into it


def test_eval_scores_pose_100_and_grasps_between_0_and_1(tmp_path, checkpoints, scene_root,
                                                         embeddings):  # fmt: skip
    result = evaluate_split(_cfg(tmp_path, scene_root, f"stage1.checkpoint={checkpoints['shape']}",
                                 f"stage1.embeddings={embeddings}"))  # fmt: skip
    assert result["method"] == "stage1"
    assert result["pose"]["10deg2cm"] == pytest.approx(100.0)  # exact poses
    assert 0.0 <= result["grasps"]["grasp/max_coverage"] <= 1.0
    assert result["grasps"]["grasp/n_predictions"] > 0


def test_embeddings_of_another_size_are_refused(tmp_path, checkpoints, embeddings):
    from scenegrasp.data.scene_data import load_embeddings, save_embeddings

    table = {k: np.concatenate([v, v]) for k, v in load_embeddings(embeddings).items()}
    wrong = tmp_path / "wrong.npz"
    save_embeddings(wrong, table)
    with pytest.raises(ConfigError, match=r"holds \d+-d embeddings but .* decodes \d+-d ones"):
        Stage1InScene.load(str(checkpoints["shape"]), wrong)


def test_missing_inputs_name_the_fix(tmp_path, checkpoints, scene_root):
    with pytest.raises(ConfigError, match=r"stage1.checkpoint=<stage-1 \.ckpt>"):
        evaluate_split(_cfg(tmp_path, scene_root))
    with pytest.raises(ConfigError, match=r"stage1\.checkpoint not found"):
        evaluate_split(_cfg(tmp_path, scene_root, f"stage1.checkpoint={tmp_path / 'no.ckpt'}"))
    with pytest.raises(ConfigError, match="run scenegrasp embed objects"):
        evaluate_split(_cfg(tmp_path, scene_root, f"stage1.checkpoint={checkpoints['shape']}",
                            f"stage1.embeddings={tmp_path / 'none.npz'}"))  # fmt: skip
