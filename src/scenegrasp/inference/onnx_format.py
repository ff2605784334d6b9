"""What an export folder holds and how a graph in it is opened: the file names, the format
version, the output names of both graphs, and the onnxruntime session. Shared by the exporter
(:mod:`.onnx_export`) and the runtime (:mod:`.onnx_backend`), so neither imports the other."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from scenegrasp.config import ScenegraspError

__all__ = [
    "DECODER_FILE",
    "DECODER_OUTPUTS",
    "EXPORT_FORMAT_VERSION",
    "MANIFEST_FILE",
    "NET_OUTPUTS",
    "SCENE_NET_FILE",
    "OnnxExportError",
    "import_runtime",
    "net_outputs",
    "open_session",
]

SCENE_NET_FILE = "scene_net.onnx"
DECODER_FILE = "shape_decoder.onnx"
MANIFEST_FILE = "export.json"
EXPORT_FORMAT_VERSION = 1
NET_OUTPUTS = ("heatmap", "segmentation", "embedding", "pose")


def net_outputs(config: Any) -> tuple[str, ...]:
    """The exported outputs of a network with ``config``: :data:`NET_OUTPUTS`, ``nocs`` when it
    has a NOCS head (the decoder fits rotations to it), ``cell_class`` when it has a cell
    class head (the decoder reads classes there) and ``yaw`` when it has yaw bins."""
    nocs = ("nocs",) if getattr(config, "nocs_head", False) else ()
    cell_class = ("cell_class",) if getattr(config, "class_head", "") == "cell" else ()
    yaw = ("yaw",) if getattr(config, "yaw_bins", 0) else ()
    return (*NET_OUTPUTS, *nocs, *cell_class, *yaw)


DECODER_OUTPUTS = ("points", "grasp_logit", "width_logits", "baseline", "approach")


class OnnxExportError(ScenegraspError, ValueError):
    """An export folder that cannot be used (missing files, another format version)."""


def import_runtime(name: str, path: str | os.PathLike[str]) -> Any:
    """The runtime module ``name`` (onnxruntime, openvino), once ``path``, the graph it is to
    open, is known to exist; a one-line error for either problem."""
    import importlib

    try:
        module = importlib.import_module(name)
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise OnnxExportError(
            f"{name} is not installed: pip install -e '.[onnx]' (or {name})"
        ) from exc
    if not Path(path).is_file():
        raise OnnxExportError(f"ONNX graph not found: {path}")
    return module


def open_session(path: str | os.PathLike[str], threads: int | None = None) -> Any:
    """An onnxruntime CPU ``InferenceSession`` on ``path`` (``threads``: intra-op threads;
    ``None``: onnxruntime's default, one per core)."""
    ort = import_runtime("onnxruntime", path)
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads is not None:
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
    # onnxruntime's workers otherwise spin after each run, taking the cores from the torch
    # stages that follow (peak finding, transforms): measured 2-3x slower stages
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
