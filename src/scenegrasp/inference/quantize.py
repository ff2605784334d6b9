"""int8 static quantisation of the exported scene network (onnxruntime's QDQ format).

::

    frames = calibration_frames(predictor, root, "train", count=32)   # as predict() feeds them
    quantize_scene_net("export/scene_net.onnx", "export/scene_net_int8.onnx", frames)

Weights are int8 per output channel, activations uint8 with ranges calibrated on real frames
(training frames, brought into the network's camera exactly as the predictor does it), in the
QDQ format: QuantizeLinear / DequantizeLinear pairs around each quantised operator, which both
onnxruntime and OpenVINO turn into int8 kernels. The last convolution of each output head stays
fp32 by default (``keep_heads_fp32``): the heatmap, segmentation and pose maps are read with
thresholds and argmaxes, where an 8-bit output grid costs accuracy for little time.

Whether a quantised model is good enough is judged by Table I on held-out frames
(:mod:`scenegrasp.evaluation.export_check`), not by a tensor tolerance.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scenegrasp.config import ScenegraspError
from scenegrasp.utils.io import atomic_path

if TYPE_CHECKING:
    from scenegrasp.inference.predictor import Predictor

__all__ = [
    "CALIBRATION_METHODS",
    "QuantizeError",
    "calibration_frames",
    "head_convolutions",
    "quantize_scene_net",
]

log = logging.getLogger(__name__)

#: onnxruntime's entropy calibration is left out: in onnxruntime 1.32 it gave exactly the minmax
#: ranges (all 57 activation scales of the fast network equal: ``python
#: experiments/int8_side_checks.py calibration``), so naming it would mislead
CALIBRATION_METHODS = ("minmax", "percentile")

#: one network input: {"rgb": (1, 3, H, W) float32, "depth": (1, 1, H, W) float32}
Feeds = dict[str, np.ndarray]


class QuantizeError(ScenegraspError, ValueError):
    """Quantisation cannot run (no calibration frames, an unknown setting)."""


def calibration_frames(
    predictor: Predictor,
    root: str | os.PathLike[str],
    split: str = "train",
    count: int = 32,
    seed: int = 0,
) -> list[Feeds]:
    """``count`` frames of ``root`` / ``split`` (spread evenly over the split, starting at a
    ``seed``-chosen offset) as the predictor feeds them to the network."""
    from scenegrasp.nocs.root import NocsRoot

    frames = NocsRoot(str(root), split, recover_poses=False)
    if len(frames) == 0:
        raise QuantizeError(f"{root} has no {split!r} frames to calibrate on")
    count = min(int(count), len(frames))
    if count < 1:
        raise QuantizeError("calibration needs at least one frame (calibration_frames >= 1)")
    offset = int(np.random.default_rng(seed).integers(len(frames)))
    picks = [(offset + i * len(frames) // count) % len(frames) for i in range(count)]
    feeds = []
    for i in picks:
        frame = frames[i]
        rgb, depth = predictor.network_inputs(
            predictor.prepare(frame.color, frame.depth, frame.intrinsics)
        )
        feeds.append({"rgb": _array(rgb), "depth": _array(depth)})
    return feeds


def _array(x: Any) -> np.ndarray:
    return np.ascontiguousarray(x.detach().cpu().float().numpy())


def head_convolutions(model: Any) -> list[str]:
    """Names of the convolutions that produce a graph output: walking back from each output
    through non-convolution nodes (activations, slices, concatenations) to the first Conv."""
    producer = {out: node for node in model.graph.node for out in node.output}
    found: list[str] = []
    for output in model.graph.output:
        stack, seen = [output.name], set()
        while stack:
            node = producer.get(stack.pop())
            if node is None or node.name in seen:
                continue
            seen.add(node.name)
            if node.op_type == "Conv":
                if node.name not in found:
                    found.append(node.name)
                continue
            stack.extend(node.input)
    return found


class _Reader:
    """onnxruntime's CalibrationDataReader over a list of feeds."""

    def __init__(self, frames: Sequence[Feeds]) -> None:
        self._frames: Iterator[Feeds] = iter(frames)

    def get_next(self) -> Feeds | None:
        return next(self._frames, None)


def quantize_scene_net(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    frames: Iterable[Feeds],
    *,
    method: str = "minmax",
    keep_heads_fp32: bool = True,
    activations: str = "uint8",
) -> dict[str, Any]:
    """Write the int8 QDQ copy of the fp32 graph ``source`` to ``target`` (atomically).

    ``activations``: ``uint8`` (asymmetric) or ``int8`` (symmetric ranges).

    Returns the settings to record beside it (method, frames, the fp32 nodes).
    """
    import onnx
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    methods = {"minmax": CalibrationMethod.MinMax, "percentile": CalibrationMethod.Percentile}
    if method not in methods:
        raise QuantizeError(
            f"unknown calibration method {method!r}; choose from {CALIBRATION_METHODS}"
        )
    activation_types = {"uint8": QuantType.QUInt8, "int8": QuantType.QInt8}
    if activations not in activation_types:
        raise QuantizeError(f"activations must be uint8 or int8, got {activations!r}")
    frames = list(frames)
    if not frames:
        raise QuantizeError("no calibration frames")
    with tempfile.TemporaryDirectory(prefix="scenegrasp_quantize_") as tmp:
        # BatchNorm folded into the convolutions, shapes inferred: what the quantiser expects.
        # The exported graph has dynamic H and W, which symbolic inference cannot resolve.
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(source), str(pre), skip_symbolic_shape=True)
        excluded = head_convolutions(onnx.load(str(pre))) if keep_heads_fp32 else []
        with atomic_path(target) as staged:  # beside the target, renamed when written
            quantize_static(
                str(pre), str(staged), _Reader(frames),
                quant_format=QuantFormat.QDQ, activation_type=activation_types[activations],
                weight_type=QuantType.QInt8, per_channel=True, calibrate_method=methods[method],
                nodes_to_exclude=excluded,
            )  # fmt: skip
    log.info("quantised %s -> %s (%d calibration frames, %s; fp32 heads: %s)", source, target,
             len(frames), method, ", ".join(excluded) or "none")  # fmt: skip
    return {"method": method, "calibration_frames": len(frames), "fp32_nodes": excluded,
            "weights": "int8 per channel", "activations": activations}  # fmt: skip
