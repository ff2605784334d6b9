"""The ``scenegrasp export`` command: a trained predictor as two ONNX graphs (``conf/export.yaml``).

::

    scenegrasp export scene_checkpoint=<stage-2 ckpt> out_dir=export/
    scenegrasp export scene_checkpoint=<ckpt> out_dir=export/ precision=int8 calibration.root=<scenes>
    python -c "from scenegrasp.inference import Predictor; Predictor.from_onnx('export/')"

Writes ``scene_net.onnx``, ``shape_decoder.onnx`` and ``export.json`` (settings, and the
measured differences to torch; :mod:`scenegrasp.inference.onnx_export`) into ``out_dir``
(default: the run folder). A difference beyond the tolerance is an error and writes no
``export.json``.

With a check root (``check.root``, else ``calibration.root``), every runtime (``check.runtimes``)
x precision is scored by Table I on its held-out frames beside torch
(:mod:`scenegrasp.evaluation.export_check`) and the table goes into ``export.json``; an fp32
graph that loses more than ``check.max_drop`` points of IoU50 or 10deg10cm fails the export.
``precision=int8`` adds ``scene_net_int8.onnx`` (:mod:`scenegrasp.inference.quantize`): it is
recorded in ``export.json`` only when it passes the same check; otherwise the command fails and
the folder keeps its fp32 export.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from scenegrasp.config import ConfigError
from scenegrasp.evaluation.export_check import Table1Error, check_table1, table1
from scenegrasp.inference.onnx_export import export_predictor
from scenegrasp.inference.onnx_format import MANIFEST_FILE, SCENE_NET_FILE
from scenegrasp.inference.predictor import Predictor
from scenegrasp.inference.runtimes import RUNTIMES
from scenegrasp.utils.io import write_json_atomic

__all__ = ["INT8_SCENE_NET_FILE", "run_export"]

log = logging.getLogger("scenegrasp")

INT8_SCENE_NET_FILE = "scene_net_int8.onnx"


def _onnx_predictors(out_dir: Path, precision: str, runtimes: list[str], threads: int | None,
                     decode: dict[str, Any]) -> dict[str, Predictor]:  # fmt: skip
    return {f"{runtime}/{precision}": Predictor.from_onnx(out_dir, threads=threads,
                                                         runtime=runtime, precision=precision,
                                                         **decode)
            for runtime in runtimes}  # fmt: skip


def _runtimes(cfg: DictConfig) -> list[str]:
    runtimes = [str(r) for r in cfg.check.runtimes]
    unknown = sorted(set(runtimes) - set(RUNTIMES))
    if unknown:
        raise ConfigError(f"check.runtimes: unknown {unknown}; choose from {list(RUNTIMES)}")
    return runtimes


def _quantize(cfg: DictConfig, predictor: Predictor, out_dir: Path) -> dict[str, Any]:
    from scenegrasp.inference.quantize import calibration_frames, quantize_scene_net

    calibration = cfg.calibration
    frames = calibration_frames(predictor, str(calibration.root), str(calibration.split),
                                int(calibration.frames))  # fmt: skip
    settings = quantize_scene_net(out_dir / SCENE_NET_FILE, out_dir / INT8_SCENE_NET_FILE, frames,
                                  method=str(calibration.method),
                                  keep_heads_fp32=bool(calibration.keep_heads_fp32),
                                  activations=str(calibration.activations))  # fmt: skip
    return {"scene_net": INT8_SCENE_NET_FILE, "root": str(calibration.root),
            "split": str(calibration.split), **settings}  # fmt: skip


def run_export(cfg: DictConfig) -> dict[str, Any]:
    """Export the predictor of ``cfg.scene_checkpoint``; returns the manifest."""
    if not cfg.get("scene_checkpoint"):
        raise ConfigError("scene_checkpoint=<stage-2 .ckpt> is required")
    scene = Path(str(cfg.scene_checkpoint))
    if not scene.is_file():
        raise ConfigError(f"scene_checkpoint not found: {scene}")
    precision = str(cfg.get("precision") or "fp32")
    if precision not in ("fp32", "int8"):
        raise ConfigError(f"precision must be fp32 or int8, got {precision!r}")
    if precision == "int8" and not cfg.calibration.get("root"):
        raise ConfigError(
            "precision=int8 needs calibration.root=<scene root> (its training frames)"
        )
    runtimes = _runtimes(cfg)
    threads = int(cfg.threads) if cfg.get("threads") else None
    shape = cfg.get("shape_checkpoint")
    out_dir = Path(str(cfg.get("out_dir") or cfg.paths.output_dir))
    predictor = Predictor.from_checkpoint(scene, shape)
    manifest = export_predictor(
        predictor,
        out_dir,
        height=int(cfg.height),
        width=int(cfg.width),
        opset=int(cfg.opset),
        atol=float(cfg.atol),
        source={"scene_checkpoint": str(scene.resolve()), "shape_checkpoint": shape},
    )
    worst = max(v["abs"] for check in manifest["checks"].values() for v in check.values())
    log.info("exported to %s; largest |onnxruntime - torch| over all checks: %.3g", out_dir, worst)
    check_root = cfg.check.get("root") or cfg.calibration.get("root")
    if precision == "int8":
        quantized = _quantize(cfg, predictor, out_dir)
    if not check_root:  # (int8 always has one: the calibration root)
        log.warning("no Table-I check of the export: give check.root=<scene root> (held-out "
                    "frames in check.split)")  # fmt: skip
        return manifest
    decode = predictor.decode_settings()
    predictors = {"torch": predictor,
                  **_onnx_predictors(out_dir, "fp32", runtimes, threads, decode)}  # fmt: skip
    if precision == "int8":
        manifest["int8"] = quantized  # read by from_onnx(precision="int8") below
        write_json_atomic(out_dir / MANIFEST_FILE, manifest)
        predictors.update(_onnx_predictors(out_dir, "int8", runtimes, threads, decode))
    split, max_drop = str(cfg.check.split), float(cfg.check.max_drop)
    results = table1(predictors, str(check_root), split, cfg.check.get("max_frames"))
    for name, row in results.items():
        log.info("Table I %-20s IoU50 %5.1f  10deg10cm %5.1f  (%d frames of %s/%s)", name,
                 row["iou50"], row["10deg10cm"], row["frames"], check_root, split)  # fmt: skip
    manifest["table1"] = {"root": str(check_root), "split": split, "max_drop": max_drop,
                          "results": results}  # fmt: skip
    fp32 = {k: v for k, v in results.items() if not k.endswith("/int8")}
    try:
        drops = check_table1(fp32, "torch", max_drop)
    except Table1Error:
        (out_dir / MANIFEST_FILE).unlink(missing_ok=True)  # an fp32 failure fails the export
        raise
    try:
        drops = check_table1(results, "torch", max_drop)
    except Table1Error:
        manifest.pop("int8", None)
        (out_dir / INT8_SCENE_NET_FILE).unlink(missing_ok=True)
        manifest["table1"]["drops"] = drops
        write_json_atomic(out_dir / MANIFEST_FILE, manifest)
        log.error("the int8 scene network fails the Table-I check; %s keeps its fp32 export",
                  out_dir)  # fmt: skip
        raise
    manifest["table1"]["drops"] = drops
    write_json_atomic(out_dir / MANIFEST_FILE, manifest)
    return manifest
