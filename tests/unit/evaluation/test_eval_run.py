"""``scenegrasp eval`` end to end on a tiny generated split, with oracle and file predictions."""

from __future__ import annotations

import itertools

import pytest
from omegaconf import open_dict

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.evaluation.oracle import OracleConfig, oracle_frame
from scenegrasp.evaluation.run import _mesh_lookup, evaluate_split
from scenegrasp.nocs.root import NocsRoot
from scenegrasp.predictions import (
    PredictionFormatError,
    PredictionSet,
    load_predictions,
)
from scenegrasp.scenes.grasps import SceneGrasps
from scenegrasp.tasks.eval import run_eval
from scenegrasp.utils.io import read_json

POSE_KEYS = ("iou25", "iou50", "iou75", "5deg2cm", "5deg5cm", "5deg10cm", "10deg2cm",
             "10deg5cm", "10deg10cm")  # fmt: skip


@pytest.fixture(scope="module")
def scene_root(make_scene_root):
    return make_scene_root("eval_scenes", "scenes.splits={train: 0, val: 0, test: 3}",
                           "scenes.config.layout.n_objects=[2,3]")  # fmt: skip


def _cfg(tmp_path, root, *overrides):
    return compose_config("eval", [f"root={root}", "split=test", "shape.n_gt_points=256",
                                   "oracle.n_points=256", *overrides],
                          output_dir=tmp_path / "run")  # fmt: skip


def test_ground_truth_scores_100_and_zero_chamfer_and_full_coverage(tmp_path, scene_root):
    result = evaluate_split(_cfg(tmp_path, scene_root))
    for key in POSE_KEYS:
        assert result["pose"][key] == pytest.approx(100.0), key
    assert result["shape"]["chamfer/mean"] == pytest.approx(0.0, abs=1e-12)
    assert result["grasps"]["grasp/max_coverage"] == pytest.approx(1.0)
    assert result["grasps"]["grasp/mean_success"] > 0.95  # labelled grasps pass the check
    assert result["missing_frames"] == []


def test_perturbed_ground_truth_degrades_monotonically(tmp_path, scene_root):
    levels = [(0, 0, 0.0), (3, 1, 0.002), (8, 3, 0.01), (20, 8, 0.03)]
    rows = []
    for rot, trans, shape in levels:
        r = evaluate_split(_cfg(tmp_path, scene_root, f"oracle.rotation_deg={rot}",
                                f"oracle.translation_cm={trans}", f"oracle.shape_noise={shape}",
                                f"oracle.grasp_cm={trans}", "grasps.enabled=true"))  # fmt: skip
        rows.append((r["pose"], r["shape"], r["grasps"]["grasp/max_coverage"]))
    for key in ("iou50", "5deg2cm", "10deg5cm", "10deg10cm"):
        values = [p[key] for p, _, _ in rows]
        assert all(a >= b - 1e-9 for a, b in itertools.pairwise(values)), (key, values)
        assert values[-1] < values[0], (key, values)
    # Chamfer grows with the shape noise; at the largest level the poses are so far off that
    # no prediction overlaps its object (IoU < 0.25): those shapes count as unmatched instead
    chamfers = [s["chamfer_cm/mean"] for _, s, _ in rows[:3]]
    assert all(a < b for a, b in itertools.pairwise(chamfers)), chamfers
    unmatched = [
        sum(v for k, v in s.items() if k.startswith("shape_unmatched/")) for _, s, _ in rows
    ]
    assert unmatched[0] == 0 and unmatched[-1] > 0
    assert rows[-1][1]["chamfer_cm/mean"] > chamfers[-1] or unmatched[-1] > unmatched[-2]
    coverages = [c for _, _, c in rows]
    assert coverages[-1] < coverages[0]


def test_prediction_file_with_a_missing_frame_counts_misses(tmp_path, scene_root):
    root = NocsRoot(scene_root, "test")
    mesh_for = _mesh_lookup(root)
    frames = []
    for i in range(1, len(root)):  # frame 0 left out
        grasps = SceneGrasps.load(f"{root.prefix(i)}_grasps.npz")
        frames.append(oracle_frame(root[i], grasps, mesh_for, OracleConfig(n_points=256)))
    path = PredictionSet.from_frames(frames, method="oracle-minus-one").save(tmp_path / "p.npz")
    assert len(load_predictions(path)) == len(root) - 1
    out = run_eval(_cfg(tmp_path, scene_root, f"predictions={path}", f"out_dir={tmp_path / 'o'}"))
    metrics = read_json(out / "metrics.json")
    assert metrics["missing_frames"] == [root.frame_ids[0]]
    assert metrics["method"] == "oracle-minus-one"
    assert 0 < metrics["pose"]["iou50"] < 100  # the missing frame's objects are misses
    for name in ("table_pose", "table_shape", "table_grasps"):
        assert (out / f"{name}.md").is_file() and (out / f"{name}.csv").is_file()
    assert "paper: SceneGrasp" in (out / "tables.md").read_text()
    assert (out / "pose_map.png").stat().st_size > 5000
    assert (out / "success_coverage.png").stat().st_size > 2000


def test_bad_inputs_are_named(tmp_path, scene_root):
    with pytest.raises(PredictionFormatError, match="no such predictions file"):
        evaluate_split(_cfg(tmp_path, scene_root, f"predictions={tmp_path / 'none.npz'}"))
    cfg = _cfg(tmp_path, scene_root, "grasps.table=sideways")
    with pytest.raises(ConfigError, match=r"grasps\.table"):
        evaluate_split(cfg)
    cfg = _cfg(tmp_path, scene_root)
    with open_dict(cfg):
        cfg.oracle.rotation_degs = 3
    with pytest.raises(ConfigError, match="rotation_degs"):
        evaluate_split(cfg)
    other = PredictionSet.from_frames([], method="x")
    other.frames["test/99999/0000"] = oracle_frame(
        NocsRoot(scene_root, "test")[0], None, lambda inst: None, OracleConfig()
    )
    other.frames["test/99999/0000"].frame_id = "test/99999/0000"
    path = other.save(tmp_path / "extra.npz")
    with pytest.raises(ConfigError, match="not in"):
        evaluate_split(_cfg(tmp_path, scene_root, f"predictions={path}"))
