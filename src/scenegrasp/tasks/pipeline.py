"""``scenegrasp pipeline``: the whole product on the embedded default data (``conf/pipeline.yaml``).

One command a newcomer runs: labelled objects, scenes in the NOCS layout, stage 1, the
stage-1 embeddings, stage 2, prediction of the held-out test split, the paper's tables, one
test frame predicted with its pictures, and the ONNX export, all into ``out_dir``::

    out_dir/                       (default outputs/pipeline)
      pipeline.json                steps, their commands, seconds, and the checkpoints
      summary.md                   the tables (pose mAP, Chamfer, grasp success) and the files
      stage1/  stage2/             the two training runs (config, checkpoints, metrics)
      embeddings.npz               stage-1 embeddings of the scene objects (stage-2 targets)
      predict_test/predictions.npz every test frame's predictions
      eval/                        tables.md, metrics.json, pose_map.png, success_coverage.png
      frame/                       overlay.png, scene.glb, predictions.json of one test frame
      onnx/                        scene_net.onnx, shape_decoder.onnx, export.json

Every step is the ``scenegrasp`` command a user would type, run as a child process (so each
keeps its own run folder and log, and a crash in one names it); the commands are logged and
kept in ``pipeline.json``. A step whose output is there is skipped, so a killed pipeline
continues with the same command (``fresh=true`` reruns everything; the generators resume
on their own). Step overrides: ``extra.<step>=[key=value, ...]``. The test split and the frame
are predicted with ``gs_threshold=0``: every decoded grasp is kept with its score, so that the
evaluation's success-coverage sweep sees the whole score range, and the frame's pictures show
each object's best grasps coloured by their score (the predictor's default keeps gs > 0.5, which
a short stage 1, calibrated to its low positive rate, rarely reaches).
"""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import ConfigError, ScenegraspError
from scenegrasp.utils.io import write_json_atomic, write_text_atomic

__all__ = ["PipelineError", "Step", "plan_steps", "run_pipeline"]

log = logging.getLogger("scenegrasp")


class PipelineError(ScenegraspError, RuntimeError):
    """A pipeline step failed; the message names it and its command."""


@dataclass(frozen=True)
class Step:
    """One command of the pipeline.

    Attributes:
        name: the step's key in ``pipeline.json`` and in ``extra``.
        args: ``scenegrasp`` arguments (without the program name); built lazily by ``make``
            because later steps need earlier steps' outputs (the best checkpoints).
        done: the file whose existence means the step has finished; ``None``: always run
            (the generators resume by themselves, skipping what is finished).
    """

    name: str
    make: Callable[[], list[str]]
    done: Path | None


def _best(run_dir: Path) -> Path:
    metrics = run_dir / "metrics.json"
    if not metrics.is_file():
        raise PipelineError(f"{metrics} not found: the training step did not finish")
    best = json.loads(metrics.read_text()).get("best_checkpoint")
    if not best:
        raise PipelineError(f"{metrics} names no best checkpoint")
    return run_dir / str(best)


def _first_test_frame(root: Path, split: str) -> Path:
    colours = sorted((root / split).glob("*/*_color.png"))
    if not colours:
        raise PipelineError(f"no frames in {root / split}")
    return Path(str(colours[0])[: -len("_color.png")])


def plan_steps(cfg: DictConfig) -> list[Step]:
    """The steps of ``cfg`` in order (module docstring)."""
    out = Path(str(cfg.out_dir))
    objects_root, scenes_root = Path(str(cfg.objects_root)), Path(str(cfg.scenes_root))
    extra = {k: [str(x) for x in v] for k, v in (cfg.get("extra") or {}).items()}
    skip = [str(x) for x in cfg.get("skip") or []]
    for what, names in (("extra", extra), ("skip", skip)):
        unknown = set(names) - set(STEP_NAMES)
        if unknown:
            raise ConfigError(
                f"{what} names unknown steps {sorted(unknown)}; steps: {list(STEP_NAMES)}"
            )
    split = str(cfg.test_split)
    stage1, stage2 = out / "stage1", out / "stage2"
    embeddings = out / "embeddings.npz"

    def step(name: str, done: Path | None, make: Callable[[], list[str]]) -> Step:
        return Step(name, lambda: [*make(), *extra.get(name, [])], done)

    steps = [
        step("objects", None, lambda: [
            "generate", "objects", f"objects={cfg.objects_preset}", f"out_dir={objects_root}"]),
        step("scenes", None, lambda: [
            "generate", "scenes", f"scenes={cfg.scenes_preset}", f"objects_root={objects_root}",
            f"out_dir={scenes_root}"]),
        step("stage1", stage1 / "metrics.json", lambda: [
            "train", "shapegrasp", f"experiment={cfg.stage1_experiment}",
            f"data.root={objects_root}", f"hydra.run.dir={stage1}"]),
        step("embed", embeddings, lambda: [
            "embed", "objects", f"checkpoint={_best(stage1)}", f"root={scenes_root}",
            f"out={embeddings}"]),
        step("stage2", stage2 / "metrics.json", lambda: [
            "train", "scenegrasp", f"experiment={cfg.stage2_experiment}",
            f"data.root={scenes_root}", f"data.embeddings_path={embeddings}",
            f"model.shape_checkpoint={_best(stage1)}", f"hydra.run.dir={stage2}"]),
        step("predict", out / "predict_test" / "predictions.npz", lambda: [
            "predict", f"scene_checkpoint={_best(stage2)}", f"root={scenes_root}",
            f"split={split}", "gs_threshold=0.0", f"out_dir={out / 'predict_test'}"]),
        step("eval", out / "eval" / "metrics.json", lambda: [
            "eval", f"predictions={out / 'predict_test' / 'predictions.npz'}",
            f"root={scenes_root}", f"split={split}", f"physics.enabled={bool(cfg.physics)}",
            f"method_name='ours ({cfg.stage2_experiment})'", f"out_dir={out / 'eval'}"]),
        step("frame", out / "frame" / "predictions.json", lambda: [
            "predict", f"scene_checkpoint={_best(stage2)}",
            f"frame={_first_test_frame(scenes_root, split)}", "gs_threshold=0.0",
            f"out_dir={out / 'frame'}"]),
    ]  # fmt: skip
    if cfg.export_onnx:
        steps.append(step("onnx", out / "onnx" / "export.json", lambda: [
            "export", f"scene_checkpoint={_best(stage2)}", f"out_dir={out / 'onnx'}",
            f"check.root={scenes_root}", f"check.split={split}"]))  # fmt: skip
    return [s for s in steps if s.name not in skip]


STEP_NAMES = ("objects", "scenes", "stage1", "embed", "stage2", "predict", "eval", "frame", "onnx")


def _run(step: Step, args: Sequence[str], log_dir: Path) -> None:
    command = [sys.executable, "-m", "scenegrasp", *args]
    log.info("step %s: scenegrasp %s", step.name, " ".join(args))
    path = log_dir / f"{step.name}.log"
    with path.open("w") as out:
        # the child's output goes to its log file; the console gets its last lines on failure
        result = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT, check=False)
    if result.returncode != 0:
        tail = "\n".join(path.read_text(errors="replace").splitlines()[-15:])
        raise PipelineError(
            f"step {step.name} failed (exit {result.returncode}): scenegrasp {' '.join(args)}\n"
            f"last lines of {path}:\n{tail}"
        )


#: The main job's floors (issue 15): (label, metrics.json section, key, to percent, floor in %,
#: strict). The evaluation writes pose mAP in percent and grasp coverage as a fraction.
PIPELINE_FLOORS = (
    ("IoU25", "pose_scalars", "iou25", 1.0, 40.0, False),
    ("10deg10cm", "pose_scalars", "10deg10cm", 1.0, 15.0, False),
    ("grasp max coverage", "grasps", "grasp/max_coverage", 100.0, 0.0, True),
)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _floor_lines(out: Path) -> list[str]:
    """The measured figures beside the main job's floors, and stage 1 beside its prior."""
    lines = ["", "## Floors", "", "| figure | measured | floor | met |", "|---|---|---|---|"]
    metrics = _read_json(out / "eval" / "metrics.json") or {}
    for label, section, key, to_percent, floor, strict in PIPELINE_FLOORS:
        value = (metrics.get(section) or {}).get(key)
        if value is None:
            lines.append(f"| {label} | - | {'>' if strict else '>='} {floor:g} | no |")
            continue
        pct = to_percent * float(value)
        met = pct > floor if strict else pct >= floor
        lines.append(f"| {label} | {pct:.1f} | {'>' if strict else '>='} {floor:g} | "
                     f"{'yes' if met else 'no'} |")  # fmt: skip
    stage1 = (_read_json(out / "stage1" / "metrics.json") or {}).get("test") or {}
    for key, label in (("gs_ap", "pooled"), ("gs_ap_object", "per-object")):
        model, prior = stage1.get(f"test/{key}"), stage1.get(f"test/prior_{key}")
        if model is None or prior is None:
            continue
        margin = float(model) - float(prior)
        lines.append(f"| stage 1 {label} grasp AP, model - category x scale prior | "
                     f"{float(model):.3f} - {float(prior):.3f} = {margin:+.3f} | > 0 | "
                     f"{'yes' if margin > 0 else 'no'} |")  # fmt: skip
    return lines


def _export_lines(manifest_path: Path) -> list[str]:
    """Table I of the exported predictor on each runtime beside torch (the export's check)."""
    check = (_read_json(manifest_path) or {}).get("table1")
    if not check:
        return []
    lines = ["", f"## The exported predictor on each runtime ({check['split']} split, "
             f"{int(next(iter(check['results'].values()))['frames'])} frames)", "",
             "The networks alone, without `predict`'s depth refinement, so these differ from "
             "the table below.", "",
             "| runtime / precision | IoU25 | IoU50 | 10deg5cm | 10deg10cm |", "|---|---|---|---|---|"]  # fmt: skip
    for name, row in check["results"].items():
        lines.append(f"| {name} | {row['iou25']:.1f} | {row['iou50']:.1f} | "
                     f"{row['10deg5cm']:.1f} | {row['10deg10cm']:.1f} |")  # fmt: skip
    return lines


def _summary(cfg: DictConfig, record: dict[str, Any]) -> str:
    out = Path(str(cfg.out_dir))
    lines = ["# scenegrasp pipeline", "",
             f"Objects `{cfg.objects_preset}`, scenes `{cfg.scenes_preset}`, stage 1 `{cfg.stage1_experiment}`, "
             f"stage 2 `{cfg.stage2_experiment}`; {record['seconds']:.0f} s in all.", "",
             "| step | seconds | command |", "|---|---|---|"]  # fmt: skip
    for name, info in record["steps"].items():
        seconds = "skipped" if info.get("skipped") else f"{info['seconds']:.0f}"
        lines.append(f"| {name} | {seconds} | `scenegrasp {' '.join(info['args'])}` |")
    lines += _floor_lines(out)
    lines += _export_lines(out / "onnx" / "export.json")
    tables = out / "eval" / "tables.md"
    if tables.is_file():
        lines += ["", tables.read_text().strip()]
    lines += ["", "Pictures: `eval/pose_map.png`, `eval/success_coverage.png`, "
              "`frame/overlay.png`, `frame/scene.glb` (each object's five best grasps, red at "
              "predicted success 0 through green at 1).", ""]  # fmt: skip
    return "\n".join(lines)


def run_pipeline(cfg: DictConfig) -> dict[str, Any]:
    """Run (or continue) the pipeline of ``cfg``; returns what ``pipeline.json`` holds."""
    out = Path(str(cfg.out_dir))
    if cfg.fresh and out.exists():
        shutil.rmtree(out)
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {"config": OmegaConf.to_container(cfg, resolve=True), "steps": {}}
    start = time.perf_counter()
    for step in plan_steps(cfg):
        args = step.make()
        if step.done is not None and step.done.exists():
            log.info("step %s: done already (%s)", step.name, step.done)
            record["steps"][step.name] = {"args": args, "skipped": True}
        else:
            t = time.perf_counter()
            _run(step, args, log_dir)
            if step.done is not None and not step.done.exists():
                raise PipelineError(f"step {step.name} finished but {step.done} is not there")
            record["steps"][step.name] = {"args": args, "seconds": time.perf_counter() - t}
        record["seconds"] = time.perf_counter() - start
        write_json_atomic(out / "pipeline.json", record)
    record["seconds"] = time.perf_counter() - start
    record.update(
        scene_checkpoint=str(_best(out / "stage2")),
        shape_checkpoint=str(_best(out / "stage1")),
        scene_root=str(cfg.scenes_root),
        test_split=str(cfg.test_split),
    )
    write_json_atomic(out / "pipeline.json", record)
    write_text_atomic(out / "summary.md", _summary(cfg, record))
    log.info("pipeline finished in %.0f s: %s", record["seconds"], out / "summary.md")
    return record
