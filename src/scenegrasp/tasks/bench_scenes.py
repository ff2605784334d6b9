"""``scenegrasp bench scenes``: fully labelled frames per second of the scene generator.

A real generation run (:func:`~scenegrasp.tasks.generate_scenes.generate_scenes`, the same code as
``generate scenes``) into a scratch folder of the run: ``scenes`` scenes of
``frames_per_scene`` views each, at the configured resolution, with ``workers`` processes. A
*fully labelled* frame is everything a training frame has on disk: colour, noisy and clean
depth, mask, NOCS map, meta and label files, and the scene grasps filtered against the table
and the neighbours.

Records: ``scenes/frames_per_s`` (wall clock of the whole run, worker start-up and the
per-process caches of meshes and distance grids included: what a user waits for),
``scenes/steady_frames_per_s`` (the same without each worker's first scene, when its caches
fill), and the median of each stage in ms, one worker's time: per scene (shared by its views)
the layout and the scene-grasp filtering, per frame the setup, render, noise and write.
"""

from __future__ import annotations

import logging
import shutil
import statistics
import time
from pathlib import Path

from omegaconf import DictConfig, open_dict

from scenegrasp.tasks.generate_scenes import SCENE_MARKER, generate_scenes
from scenegrasp.utils.bench import BenchRecord, machine_settings
from scenegrasp.utils.io import read_json
from scenegrasp.utils.jobs import worker_count

__all__ = ["run_bench_scenes"]

log = logging.getLogger(__name__)


def run_bench_scenes(cfg: DictConfig) -> list[BenchRecord]:
    out_dir = Path(str(cfg.paths.output_dir)) / "bench_scenes"
    if out_dir.exists():
        shutil.rmtree(out_dir)
    n_scenes = int(cfg.scenes_to_time)
    with open_dict(cfg):
        cfg.out_dir = str(out_dir)
        cfg.scenes.splits = {"test": n_scenes}
        cfg.overwrite = True
    t0 = time.perf_counter()
    generate_scenes(cfg)
    wall = time.perf_counter() - t0

    entries = [read_json(p) for p in sorted(out_dir.glob(f"*/*/{SCENE_MARKER}"))]
    frames = [f for e in entries for f in e["frames"]]
    workers = max(1, min(worker_count(cfg.get("workers")), n_scenes))
    # each worker's first scene fills its caches: leave out the slowest `workers` scenes' time
    scene_seconds = sorted(e["seconds"] for e in entries)
    warm = scene_seconds[: max(len(scene_seconds) - workers, 1)]
    warm_frames = len(warm) * int(cfg.scenes.config.frames_per_scene)
    intr = cfg.scenes.config.intrinsics
    settings = {"resolution": f"{intr.width}x{intr.height}", "workers": workers,
                "scenes": n_scenes, "frames": len(frames),
                "frames_per_scene": int(cfg.scenes.config.frames_per_scene),
                "shadows": bool(cfg.scenes.config.appearance.shadows), **machine_settings()}  # fmt: skip
    records = [
        BenchRecord("scenes/frames_per_s", len(frames) / wall, "fps", settings),
        BenchRecord(
            "scenes/steady_frames_per_s", workers * warm_frames / sum(warm), "fps", settings
        ),
        BenchRecord("scenes/wall_s", wall, "s", settings),
    ]
    for stage in ("layout", "setup", "render", "noise", "grasps", "write"):
        values = [f["seconds"].get(stage, 0.0) for f in frames]
        if stage in ("layout", "grasps"):  # once per scene, shared by its views
            values = [v for v in values if v > 0]
        records.append(BenchRecord(f"scenes/{stage}_ms_median",
                                   1e3 * statistics.median(values), "ms", settings))  # fmt: skip
    total = [sum(f["seconds"].values()) for f in frames]
    records.append(BenchRecord("scenes/frame_ms_median", 1e3 * statistics.median(total), "ms",
                               settings))  # fmt: skip
    if not cfg.get("keep_output", False):
        shutil.rmtree(out_dir, ignore_errors=True)
    return records
