"""The ``scenegrasp export`` command: a trained predictor as two ONNX graphs (``conf/export.yaml``).

::

    scenegrasp export scene_checkpoint=<stage-2 ckpt> out_dir=export/
    python -c "from scenegrasp.inference import Predictor; Predictor.from_onnx('export/')"

Writes ``scene_net.onnx``, ``shape_decoder.onnx`` and ``export.json`` (settings, and the
measured differences to torch; :mod:`scenegrasp.inference.onnx_export`) into ``out_dir``
(default: the run folder). A difference beyond the tolerance is an error and writes no
``export.json``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from scenegrasp.config import ConfigError
from scenegrasp.inference.onnx_export import export_predictor
from scenegrasp.inference.predictor import Predictor

__all__ = ["run_export"]

log = logging.getLogger("scenegrasp")


def run_export(cfg: DictConfig) -> dict[str, Any]:
    """Export the predictor of ``cfg.scene_checkpoint``; returns the manifest."""
    if not cfg.get("scene_checkpoint"):
        raise ConfigError("scene_checkpoint=<stage-2 .ckpt> is required")
    scene = Path(str(cfg.scene_checkpoint))
    if not scene.is_file():
        raise ConfigError(f"scene_checkpoint not found: {scene}")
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
    return manifest
