"""``scenegrasp pipeline``: the step plan, skipping and failures (fast, with a fake runner), and
the whole pipeline on tiny data as child processes (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.tasks import pipeline
from scenegrasp.tasks.pipeline import PipelineError, plan_steps, run_pipeline

pytestmark = pytest.mark.usefixtures("clean_run_env")


def _cfg(tmp_path: Path, *overrides: str):
    """The pipeline config with every path under ``tmp_path`` (never the working folder)."""
    return compose_config("pipeline", [f"paths.root_dir={tmp_path}", f"out_dir={tmp_path / 'out'}",
                                       *overrides], output_dir=tmp_path / "run")  # fmt: skip


def _extra(step: str, *overrides: str) -> str:
    """The Hydra override ``extra.<step>=['a=1', ...]`` (elements with ``=`` need quotes)."""
    return f"extra.{step}=[" + ",".join(f"'{o}'" for o in overrides) + "]"


def _fake_training(run_dir: Path) -> None:
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "best.ckpt").write_bytes(b"")
    (run_dir / "metrics.json").write_text(json.dumps({"best_checkpoint": "checkpoints/best.ckpt"}))


def test_plan_orders_the_steps_and_wires_outputs(tmp_path):
    cfg = _cfg(tmp_path, "extra.stage2=['trainer.max_epochs=3']", "skip=[objects]")
    steps = plan_steps(cfg)
    assert [s.name for s in steps] == ["scenes", "stage1", "embed", "stage2", "predict", "eval",
                                       "frame", "onnx"]  # fmt: skip
    out = tmp_path / "out"
    _fake_training(out / "stage1")
    _fake_training(out / "stage2")
    scenes = Path(str(cfg.scenes_root))
    (scenes / "test" / "00000").mkdir(parents=True)
    (scenes / "test" / "00000" / "0000_color.png").write_bytes(b"")
    by_name = {s.name: s.make() for s in steps}
    assert f"checkpoint={out / 'stage1' / 'checkpoints' / 'best.ckpt'}" in by_name["embed"]
    # the frame keeps every grasp with its score, so its pictures show each object's best ones
    assert "gs_threshold=0.0" in by_name["frame"]
    assert f"frame={scenes / 'test' / '00000' / '0000'}" in by_name["frame"]
    stage2 = by_name["stage2"]
    assert stage2[:3] == ["train", "scenegrasp", "experiment=pipeline_stage2"]
    assert stage2[-1] == "trainer.max_epochs=3"
    assert f"data.embeddings_path={out / 'embeddings.npz'}" in stage2
    assert f"scene_checkpoint={out / 'stage2' / 'checkpoints' / 'best.ckpt'}" in by_name["predict"]
    assert f"predictions={out / 'predict_test' / 'predictions.npz'}" in by_name["eval"]
    # the export is judged by Table I on the test split, on every runtime beside torch
    assert {f"check.root={scenes}", "check.split=test"} <= set(by_name["onnx"])


def test_unknown_step_names_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown steps"):
        plan_steps(_cfg(tmp_path, "+extra.stage3=['a=1']"))
    with pytest.raises(ConfigError, match="skip names unknown steps"):
        plan_steps(_cfg(tmp_path, "skip=[stag1]"))


def test_finished_steps_are_skipped_and_a_failure_names_its_step(tmp_path, monkeypatch):
    cfg = _cfg(tmp_path, "skip=[objects,scenes]", "export_onnx=false")
    out = tmp_path / "out"
    ran: list[str] = []

    def fake_run(step, args, log_dir):
        ran.append(step.name)
        if step.name == "stage1":
            _fake_training(out / "stage1")
        elif step.name == "predict":
            raise PipelineError("step predict failed")
        else:
            step.done.parent.mkdir(parents=True, exist_ok=True)
            step.done.write_text("{}")

    monkeypatch.setattr(pipeline, "_run", fake_run)
    _fake_training(out / "stage2")  # stage 2 finished in an earlier invocation
    with pytest.raises(PipelineError, match="predict"):
        run_pipeline(cfg)
    assert ran == ["stage1", "embed", "predict"]
    record = json.loads((out / "pipeline.json").read_text())
    assert record["steps"]["stage2"]["skipped"] is True
    assert set(record["steps"]) == {"stage1", "embed", "stage2"}


def test_a_step_must_leave_its_output(tmp_path, monkeypatch):
    monkeypatch.setattr(pipeline, "_run", lambda step, args, log_dir: None)
    with pytest.raises(PipelineError, match=r"stage1 finished but .*metrics\.json"):
        run_pipeline(_cfg(tmp_path, "skip=[objects,scenes]"))


@pytest.mark.slow
def test_the_whole_pipeline_on_tiny_data(tiny_object_set, tmp_path):
    """Every step as a child process on the tiny object set (about 2 min on 2 cores)."""
    cfg = _cfg(
        tmp_path, "skip=[objects]", f"objects_root={tiny_object_set}", "scenes_preset=tiny",
        f"scenes_root={tmp_path / 'scenes'}", "stage1_experiment=stage1_tiny",
        "stage2_experiment=stage2_tiny",
        _extra("scenes", "scenes.config.intrinsics.height=128", "scenes.config.intrinsics.cy=63.5",
               "workers=0", "contact_sheet.enabled=false"),
        _extra("stage1", "trainer=cpu", "scale_figure.enabled=false", "data.n_points=128",
               "model.model_config.n_points=128", "trainer.max_epochs=1"),
        _extra("stage2", "trainer=cpu", "trainer.max_epochs=1"),
        _extra("frame", "heatmap_threshold=0.0"),
    )  # fmt: skip
    record = run_pipeline(cfg)
    out = tmp_path / "out"
    assert Path(record["scene_checkpoint"]).is_file() and Path(record["shape_checkpoint"]).is_file()
    for path in ("eval/tables.md", "eval/metrics.json", "frame/scene.glb", "onnx/export.json",
                 "predict_test/predictions.npz", "summary.md"):  # fmt: skip
        assert (out / path).is_file(), path
    overlay = cv2.imread(str(out / "frame" / "overlay.png"))
    assert overlay is not None and overlay.shape[:2] == (128, 160)
    # the frame keeps every grasp with its score, so each object shows its best ones
    frame = json.loads((out / "frame" / "predictions.json").read_text())
    assert all(o["n_grasps"] > 0 for o in frame["objects"])
    summary = (out / "summary.md").read_text()
    assert "IoU50" in summary and "| openvino/fp32 |" in summary
    # a second run skips every finished step
    again = run_pipeline(cfg)
    assert all(info.get("skipped") for name, info in again["steps"].items() if name != "scenes")


def test_summary_floors_read_the_eval_and_stage1_metrics(tmp_path):
    from scenegrasp.tasks.pipeline import _floor_lines

    (tmp_path / "eval").mkdir()
    (tmp_path / "stage1").mkdir()
    (tmp_path / "eval" / "metrics.json").write_text(json.dumps(
        {"pose_scalars": {"iou25": 52.0, "10deg10cm": 10.0}, "grasps": {"grasp/max_coverage": 0.0}}
    ))  # fmt: skip
    (tmp_path / "stage1" / "metrics.json").write_text(json.dumps(
        {"test": {"test/gs_ap": 0.6, "test/prior_gs_ap": 0.5}}
    ))  # fmt: skip
    rows = {line.split(" | ")[0].strip("| "): line for line in _floor_lines(tmp_path)}
    assert rows["IoU25"].endswith("| 52.0 | >= 40 | yes |")
    assert rows["10deg10cm"].endswith("| 10.0 | >= 15 | no |")
    assert rows["grasp max coverage"].endswith("| 0.0 | > 0 | no |")
    assert (
        "0.600 - 0.500 = +0.100 | > 0 | yes"
        in rows["stage 1 pooled grasp AP, model - category x scale prior"]
    )
    # a missing eval is shown as not met, not as a crash
    (tmp_path / "eval" / "metrics.json").unlink()
    assert all(line.endswith("| no |") for line in _floor_lines(tmp_path)[5:8])


def test_summary_shows_the_export_check_per_runtime(tmp_path):
    from scenegrasp.tasks.pipeline import _export_lines

    assert _export_lines(tmp_path / "missing.json") == []
    row = {"iou25": 30.0, "iou50": 4.0, "10deg5cm": 20.0, "10deg10cm": 40.0, "frames": 60.0}
    (tmp_path / "export.json").write_text(json.dumps(
        {"table1": {"split": "test", "results": {"torch": row, "openvino/fp32": row}}}))  # fmt: skip
    lines = _export_lines(tmp_path / "export.json")
    assert "(test split, 60 frames)" in lines[1]
    assert "| openvino/fp32 | 30.0 | 4.0 | 20.0 | 40.0 |" in lines
