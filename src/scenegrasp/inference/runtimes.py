"""The runtimes an exported graph can run on: onnxruntime and OpenVINO, behind one small interface.

Both read the same ``.onnx`` file (fp32, or the int8 QDQ graph of :mod:`.quantize`), so an
export folder serves either. :func:`open_graph` returns a :class:`GraphSession`: ``run(names,
feeds)`` like onnxruntime's ``InferenceSession.run`` and ``input_names``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from scenegrasp.inference.onnx_format import OnnxExportError, import_runtime, open_session

__all__ = ["RUNTIMES", "GraphSession", "OpenVinoSession", "OrtSession", "open_graph"]

RUNTIMES = ("onnxruntime", "openvino")


class GraphSession(Protocol):
    """An opened graph: its input names and ``run``."""

    @property
    def input_names(self) -> tuple[str, ...]: ...

    def run(self, names: Sequence[str], feeds: Mapping[str, np.ndarray]) -> list[np.ndarray]: ...


class OrtSession:
    """An onnxruntime CPU session (:func:`~.onnx_format.open_session`'s settings)."""

    def __init__(self, path: str | os.PathLike[str], threads: int | None = None) -> None:
        self.session = open_session(path, threads)
        self.input_names = tuple(i.name for i in self.session.get_inputs())

    def run(self, names: Sequence[str], feeds: Mapping[str, np.ndarray]) -> list[np.ndarray]:
        return list(self.session.run(list(names), dict(feeds)))


class OpenVinoSession:
    """An OpenVINO CPU model compiled from the ONNX file, tuned for latency (batch 1).

    fp32 graphs run in fp32 (``INFERENCE_PRECISION_HINT``: OpenVINO would otherwise use bf16 on
    CPUs that have it, a different model); the int8 QDQ graph runs its quantised layers in int8.
    The input shapes are dynamic, as exported; OpenVINO compiles each new shape on first use.
    """

    def __init__(self, path: str | os.PathLike[str], threads: int | None = None) -> None:
        ov = import_runtime("openvino", path)
        settings: dict[str, Any] = {
            "PERFORMANCE_HINT": "LATENCY",
            "INFERENCE_PRECISION_HINT": "f32",
        }
        if threads is not None:
            settings["INFERENCE_NUM_THREADS"] = int(threads)
        self.model = ov.Core().compile_model(str(path), "CPU", settings)
        self.request = self.model.create_infer_request()
        # OpenVINO gives a port every name of the tensors it merged (an input and the Cast
        # after it): the ports are found by the graph's own names
        self._inputs = {n: port for port in self.model.inputs for n in port.get_names()}
        self._outputs = {n: port for port in self.model.outputs for n in port.get_names()}
        self.input_names = tuple(n for n in _graph_inputs(path) if n in self._inputs)

    def run(self, names: Sequence[str], feeds: Mapping[str, np.ndarray]) -> list[np.ndarray]:
        result = self.request.infer({self._inputs[k]: v for k, v in feeds.items()})
        # copies: the request reuses its output buffers on the next call
        return [np.array(result[self._outputs[n]]) for n in names]


def _graph_inputs(path: str | os.PathLike[str]) -> list[str]:
    """The input names of an ONNX file (its weights are not loaded)."""
    import onnx

    graph = onnx.load(str(path), load_external_data=False).graph
    weights = {t.name for t in graph.initializer}
    return [i.name for i in graph.input if i.name not in weights]


def open_graph(
    path: str | os.PathLike[str], runtime: str = "onnxruntime", threads: int | None = None
) -> GraphSession:
    """``path`` opened on ``runtime`` (one of :data:`RUNTIMES`) with ``threads`` intra-op
    threads (``None``: the runtime's default)."""
    if runtime == "onnxruntime":
        return OrtSession(path, threads)
    if runtime == "openvino":
        return OpenVinoSession(path, threads)
    raise OnnxExportError(f"unknown runtime {runtime!r}; choose from {', '.join(RUNTIMES)}")
