"""The predictor's two networks on onnxruntime or OpenVINO (graphs from :mod:`.onnx_export`).

:class:`OnnxSceneNet` and :class:`OnnxShapeDecoder` stand in for the torch
:class:`~scenegrasp.models.scene_net.network.SceneGraspNet` and
:class:`~scenegrasp.models.shape_grasp_ae.ShapeGraspAE` inside
:class:`~scenegrasp.inference.predictor.Predictor`: the same call signatures, torch tensors in
and out (CPU), so peak finding, decoding and the camera handling are the same code for both
backends. :func:`read_manifest` checks an export folder before anything is loaded; a folder
exported with ``precision=int8`` also holds the int8 scene network (:mod:`.quantize`), which
``precision="int8"`` loads.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scenegrasp.encoding.pose_anchor import PoseAnchor, decode_anchor
from scenegrasp.inference.onnx_format import (
    DECODER_OUTPUTS,
    EXPORT_FORMAT_VERSION,
    MANIFEST_FILE,
    OnnxExportError,
    net_outputs,
    open_session,
)
from scenegrasp.inference.runtimes import open_graph
from scenegrasp.models.components.shape_grasp_decoder import ShapeGraspOutput
from scenegrasp.models.scene_net.network import SceneGraspNetConfig, check_scene_inputs

__all__ = [
    "PRECISIONS",
    "DecoderInfo",
    "OnnxSceneNet",
    "OnnxShapeDecoder",
    "load_onnx_networks",
    "open_session",
    "read_manifest",
    "scene_net_file",
]

#: ``fp32``: the exported graph; ``int8``: its statically quantised copy (``precision=int8``)
PRECISIONS = ("fp32", "int8")


def read_manifest(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """The folder's ``export.json``, checked (format version, the two graph files)."""
    folder = Path(directory)
    path = folder / MANIFEST_FILE
    if not path.is_file():
        raise OnnxExportError(
            f"{path} not found: not a finished export folder (make one with `scenegrasp export "
            "scene_checkpoint=<stage-2 ckpt> out_dir=<folder>`)"
        )
    try:
        manifest = json.loads(path.read_text())
    except ValueError as exc:
        raise OnnxExportError(f"{path} is not valid JSON: {exc}") from exc
    version = manifest.get("format_version")
    if version != EXPORT_FORMAT_VERSION:
        raise OnnxExportError(
            f"{path} has format_version {version!r}; this version reads {EXPORT_FORMAT_VERSION}"
        )
    for key in ("scene_net", "shape_decoder"):
        if not (folder / str(manifest.get(key))).is_file():
            raise OnnxExportError(f"{folder / str(manifest.get(key))} ({key}) not found")
    return dict(manifest)


def scene_net_file(manifest: Mapping[str, Any], precision: str, folder: Path) -> Path:
    """The scene-network graph of ``precision`` in an export folder (checked to exist)."""
    if precision not in PRECISIONS:
        raise OnnxExportError(f"unknown precision {precision!r}; choose from {PRECISIONS}")
    if precision == "fp32":
        return folder / str(manifest["scene_net"])
    quantized = manifest.get("int8")
    if not isinstance(quantized, Mapping) or not (folder / str(quantized["scene_net"])).is_file():
        raise OnnxExportError(
            f"{folder} has no int8 scene network: export with `scenegrasp export precision=int8 "
            "calibration.root=<scene root>`"
        )
    return folder / str(quantized["scene_net"])


class OnnxSceneNet:
    """The scene network on onnxruntime: ``net(rgb, depth) -> {heatmap, segmentation,
    embedding, pose}`` like :meth:`SceneGraspNet.forward` (without the training-only maps).

    Args:
        path: ``scene_net.onnx``; ``config``: the network config it was exported from.
        threads: intra-op threads (``None``: the runtime's default).
        runtime: ``onnxruntime`` or ``openvino`` (:mod:`.runtimes`).
    """

    def __init__(self, path: str | os.PathLike[str], config: SceneGraspNetConfig,
                 threads: int | None = None, scale_prior: Sequence[float] | None = None,
                 runtime: str = "onnxruntime") -> None:  # fmt: skip
        self.config = config
        self.runtime = runtime
        self.session = open_graph(path, runtime, threads)
        self.scale_prior = None if scale_prior is None else torch.tensor(scale_prior)

    def pose_decoding(self, depth: Tensor, intrinsics: Tensor) -> PoseAnchor | None:
        """What decoding the outputs needs besides them (see
        :func:`~scenegrasp.encoding.pose_anchor.decode_anchor`)."""
        prior = None if self.scale_prior is None else self.scale_prior.to(depth.device)
        return decode_anchor(self.config, depth, intrinsics, prior)

    def __call__(self, rgb: Tensor, depth: Tensor) -> dict[str, Tensor]:
        """(B, 3, H, W) RGB [0, 1], (B, 1, H, W) depth m; H, W multiples of 32."""
        check_scene_inputs(rgb, depth, values=self.config.check_inputs)
        feeds = {
            "rgb": np.ascontiguousarray(rgb.detach().cpu().float().numpy()),
            "depth": np.ascontiguousarray(depth.detach().cpu().float().numpy()),
        }
        names = net_outputs(self.config)
        outputs = self.session.run(list(names), feeds)
        return {k: torch.from_numpy(v) for k, v in zip(names, outputs, strict=True)}


@dataclass(frozen=True)
class DecoderInfo:
    """What the predictor reads of the decoder besides ``decode``."""

    embedding_dim: int
    max_width: float


class OnnxShapeDecoder:
    """The stage-1 decoder on onnxruntime: ``decode(embedding (K, E), scale (K,))`` ->
    :class:`~scenegrasp.models.components.shape_grasp_decoder.ShapeGraspOutput`."""

    def __init__(self, path: str | os.PathLike[str], info: DecoderInfo,
                 threads: int | None = None, runtime: str = "onnxruntime") -> None:  # fmt: skip
        self.config = info
        self.session = open_graph(path, runtime, threads)
        #: the graph takes NOCS class ids (a decoder with a category x scale grasp prior)
        self.takes_category = "category" in self.session.input_names

    def decode(
        self, embedding: Tensor, scale: Tensor, category: Tensor | None = None
    ) -> ShapeGraspOutput:
        e = self.config.embedding_dim
        if embedding.ndim != 2 or embedding.shape[1] != e or scale.shape != embedding.shape[:1]:
            raise ValueError(
                f"embedding must be (K, {e}) and scale (K,), got {tuple(embedding.shape)} and "
                f"{tuple(scale.shape)}"
            )
        feeds = {
            "embedding": np.ascontiguousarray(embedding.detach().cpu().float().numpy()),
            "scale": np.ascontiguousarray(scale.detach().cpu().float().numpy()),
        }
        if self.takes_category:
            if category is None or category.shape != scale.shape:
                raise ValueError(
                    "this decoder adds the category x scale grasp prior: pass category=(K,) "
                    "int64 NOCS class ids"
                )
            feeds["category"] = np.ascontiguousarray(category.detach().cpu().long().numpy())
        out = dict(zip(DECODER_OUTPUTS, self.session.run(list(DECODER_OUTPUTS), feeds),
                       strict=True))  # fmt: skip
        return ShapeGraspOutput(**{k: torch.from_numpy(v) for k, v in out.items()},
                                max_width=self.config.max_width)  # fmt: skip


def load_onnx_networks(directory: str | os.PathLike[str], threads: int | None = None,
                       runtime: str = "onnxruntime", precision: str = "fp32"
                       ) -> tuple[OnnxSceneNet, OnnxShapeDecoder, Mapping[str, Any]]:  # fmt: skip
    """The two networks of an export folder on ``runtime`` (the scene network at
    ``precision``; the decoder stays fp32) and its manifest."""
    from scenegrasp.config import dataclass_from_config

    folder = Path(directory)
    manifest = read_manifest(folder)
    # exports from before pose_encoding existed hold the paper's absolute pose channels
    saved = {"pose_encoding": "absolute", **dict(manifest["net_config"])}
    config = dataclass_from_config(SceneGraspNetConfig, saved, "net_config")
    decoder = manifest["decoder"]
    info = DecoderInfo(int(decoder["embedding_dim"]), float(decoder["max_width"]))
    net = OnnxSceneNet(scene_net_file(manifest, precision, folder), config, threads,
                       manifest.get("scale_prior"), runtime)  # fmt: skip
    shape = OnnxShapeDecoder(folder / manifest["shape_decoder"], info, threads, runtime)
    return net, shape, manifest
