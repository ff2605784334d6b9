"""``scenegrasp bench eval``: the evaluation engine's speed.

* ``eval/pose_map_seconds``: NOCS pose mAP (all reported metrics and the curves) of ``n_frames``
  synthetic frames with ``n_objects`` ground-truth objects each (plus false positives), exact
  IoU, and the same with ``legacy_iou``, with the IoU75 each gives on those frames;
* ``eval/grasp_check_per_s``: analytic grasp checks per second on a 5-object table-top scene,
  for plausible predictions and for collision-free ones (the box test's worst case)
  (:func:`~scenegrasp.evaluation.grasp_success.bench_grasp_check`).
"""

from __future__ import annotations

import time

from omegaconf import DictConfig

from scenegrasp.utils.bench import BenchRecord, machine_settings

__all__ = ["run_bench_eval"]


def run_bench_eval(cfg: DictConfig) -> list[BenchRecord]:
    from scenegrasp.evaluation.grasp_success import bench_grasp_check
    from scenegrasp.metrics.pose_map import PoseEvalConfig
    from scenegrasp.metrics.pose_metric import evaluate_pose, synthetic_scenes

    n_frames, n_objects = int(cfg.n_frames), int(cfg.n_objects)
    gts, preds = synthetic_scenes(n_frames, n_objects, int(cfg.seed))
    base = {"frames": n_frames, "objects_per_frame": n_objects, **machine_settings()}
    records = []
    for legacy in (False, True):
        t0 = time.perf_counter()
        result = evaluate_pose(preds, gts, PoseEvalConfig(legacy_iou=legacy))
        seconds = time.perf_counter() - t0
        settings = {**base, "iou": "legacy" if legacy else "exact"}
        records.append(BenchRecord("eval/pose_map_seconds", seconds, "s", settings))
        # the same synthetic predictions under both IoUs: how far the legacy one inflates
        records.append(BenchRecord("eval/iou75", float(result["iou75"]), "%", settings))
    grasp = bench_grasp_check(int(cfg.n_grasps), int(cfg.repeats), int(cfg.seed))
    for workload in ("random", "free"):
        if f"{workload}_grasps_per_s" in grasp:
            records.append(BenchRecord(
                "eval/grasp_check_per_s", grasp[f"{workload}_grasps_per_s"], "grasps/s",
                {"workload": workload, "grasps": int(cfg.n_grasps), "objects": grasp["n_objects"],
                 "faces": grasp["n_faces"], **machine_settings()}))  # fmt: skip
    return records
