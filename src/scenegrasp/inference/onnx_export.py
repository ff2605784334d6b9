"""Export the scene network and the stage-1 decoder to ONNX, and check them against torch.

::

    predictor = Predictor.from_checkpoint("stage2.ckpt")
    manifest = export_predictor(predictor, "export/")      # scene_net.onnx, shape_decoder.onnx
    onnx_predictor = Predictor.from_onnx("export/")         # the same predict() on onnxruntime

Two graphs, because the predictor runs two passes with a data-dependent step between them
(peak finding picks K objects):

* ``scene_net.onnx``: ``rgb`` (1, 3, H, W) float32 [0, 1], ``depth`` (1, 1, H, W) float32 m ->
  ``heatmap`` (1, 1, H, W), ``segmentation`` (1, C, H, W), ``embedding`` (1, E, H/8, W/8),
  ``pose`` (1, R + 4, H/8, W/8). H and W are dynamic (multiples of 32), the batch is too.
* ``shape_decoder.onnx``: ``embedding`` (K, E), ``scale`` (K,) m -> ``points`` (K, N, 3),
  ``grasp_logit`` (K, N), ``width_logits`` (K, N, bins), ``baseline`` (K, N, 3), ``approach``
  (K, N, 3); K is dynamic.

``export.json`` beside them holds what the predictor needs besides the weights (the network
config, the decoder's embedding size and gripper width, the training camera, the peak-finding
defaults) and the check: both graphs are run on onnxruntime at the export size and at one
other size (and K = 1 and K = 10) and compared with torch. **Tolerance rule**: every output
must satisfy ``max |onnx - torch| <= atol * max(1, max |torch|)`` (``atol`` = 1e-4): an absolute
1e-4 for the O(1) outputs of a trained network, relative for the large raw outputs of an
untrained one, where float32 rounding differences alone exceed 1e-4. The unit ``baseline`` and
``approach`` directions are judged on their differences times ``min(1, n)``, ``n`` the norm of
the raw vector each was normalised from (torch side): for a nearly degenerate raw vector (an
approach almost parallel to the baseline) normalising multiplies the rounding by ``1 / n`` in
any backend, so its unweighted difference says nothing about the graph; the unweighted one is
recorded too (``abs_unweighted``). A failed check raises
:class:`ExportError` and leaves no ``export.json`` (the predictor refuses a folder without it).

The TorchScript-based exporter (``dynamo=False``) is used: it handles the dynamic sizes of this
network and exports in seconds (the dynamo exporter gave the same graph in ~25 s here).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor, nn

from scenegrasp.config import ScenegraspError
from scenegrasp.inference.onnx_format import (
    DECODER_FILE,
    DECODER_OUTPUTS,
    EXPORT_FORMAT_VERSION,
    MANIFEST_FILE,
    NET_OUTPUTS,  # noqa: F401  (importable from here, as before)
    SCENE_NET_FILE,
    net_outputs,
    open_session,
)
from scenegrasp.models.components.shape_grasp_decoder import gram_schmidt_norms
from scenegrasp.utils.io import atomic_path, write_json_atomic

if TYPE_CHECKING:
    from scenegrasp.inference.predictor import Predictor
    from scenegrasp.models.scene_net.network import SceneGraspNet
    from scenegrasp.models.shape_grasp_ae import ShapeGraspAE

# the folder's format (file names, output names) is in onnx_format
__all__ = [
    "ExportError",
    "export_decoder",
    "export_predictor",
    "export_scene_net",
    "max_differences",
]

DEFAULT_OPSET = 17


class ExportError(ScenegraspError, RuntimeError):
    """The export failed, or its outputs differ from torch beyond the tolerance."""


class _NetGraph(nn.Module):
    """The scene network with a tuple of :data:`NET_OUTPUTS` (ONNX has no dict outputs)."""

    def __init__(self, net: SceneGraspNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, rgb: Tensor, depth: Tensor) -> tuple[Tensor, ...]:
        outputs = self.net(rgb, depth)
        return tuple(outputs[k] for k in net_outputs(self.net.config))


class _DecoderGraph(nn.Module):
    """The stage-1 decoder with a tuple of :data:`DECODER_OUTPUTS`; a decoder with a category x
    scale grasp prior takes a third input, ``category`` (K,) int64."""

    def __init__(self, autoencoder: ShapeGraspAE) -> None:
        super().__init__()
        self.autoencoder = autoencoder

    def forward(
        self, embedding: Tensor, scale: Tensor, category: Tensor | None = None
    ) -> tuple[Tensor, ...]:
        decoded = self.autoencoder.decode(embedding, scale, category=category)
        return tuple(getattr(decoded, k) for k in DECODER_OUTPUTS)


def decoder_inputs(autoencoder: Any) -> tuple[str, ...]:
    """The decoder graph's inputs: ``embedding``, ``scale`` (and ``category`` with a prior)."""
    prior = getattr(autoencoder, "prior_table", None) is not None
    return ("embedding", "scale", "category") if prior else ("embedding", "scale")


def _export(module: nn.Module, args: tuple[Tensor, ...], path: Path, inputs: Sequence[str],
            outputs: Sequence[str], dynamic: Mapping[str, Mapping[int, str]],
            opset: int) -> None:  # fmt: skip
    try:
        with atomic_path(path) as tmp, warnings.catch_warnings(), torch.no_grad():
            # shape checks inside the models become constants in the trace: expected, harmless
            warnings.simplefilter("ignore")
            torch.onnx.export(module.eval(), args, str(tmp), input_names=list(inputs),
                              output_names=list(outputs), dynamic_axes=dict(dynamic),
                              opset_version=opset, dynamo=False)  # fmt: skip
    except Exception as exc:
        raise ExportError(f"ONNX export to {path} failed: {exc}") from exc


def export_scene_net(net: SceneGraspNet, path: str | os.PathLike[str], height: int = 480,
                     width: int = 640, opset: int = DEFAULT_OPSET) -> Path:  # fmt: skip
    """Write ``net`` (eval mode) to ``path`` with dynamic batch, H and W; traced at H x W."""
    from scenegrasp.models.scene_net.network import CELL_OUTPUTS, SIZE_DIVISOR

    if height % SIZE_DIVISOR or width % SIZE_DIVISOR:
        raise ExportError(f"export size must be multiples of {SIZE_DIVISOR}, got {height}x{width}")
    rgb = torch.rand(1, 3, height, width)
    depth = 0.4 + torch.rand(1, 1, height, width)
    spatial = {0: "batch", 2: "height", 3: "width"}
    cells = {0: "batch", 2: "cell_height", 3: "cell_width"}
    names = net_outputs(net.config)
    dynamic = {k: cells if k in CELL_OUTPUTS else spatial for k in ("rgb", "depth", *names)}
    out = Path(path)
    _export(_NetGraph(net).eval(), (rgb, depth), out, ("rgb", "depth"), names, dynamic, opset)
    return out


def export_decoder(autoencoder: ShapeGraspAE, path: str | os.PathLike[str],
                   opset: int = DEFAULT_OPSET) -> Path:  # fmt: skip
    """Write the stage-1 decoder (``autoencoder.decode``) to ``path`` with a dynamic K."""
    e = int(autoencoder.config.embedding_dim)
    embedding, scale = torch.randn(3, e), torch.tensor([0.1, 0.2, 0.3])
    inputs = decoder_inputs(autoencoder)
    args: tuple[Tensor, ...] = (embedding, scale)
    if "category" in inputs:
        args = (*args, torch.tensor([1, 2, 3]))
    objects = {0: "objects"}
    dynamic = {name: objects for name in (*inputs, *DECODER_OUTPUTS)}
    out = Path(path)
    _export(_DecoderGraph(autoencoder).eval(), args, out, inputs, DECODER_OUTPUTS, dynamic,
            opset)  # fmt: skip
    return out


def max_differences(
    reference: Sequence[Tensor],
    got: Sequence[np.ndarray],
    names: Sequence[str],
    conditioning: Mapping[str, np.ndarray] | None = None,
) -> dict[str, dict[str, float]]:
    """Per output: ``abs`` = max |got - reference| and ``scale`` = max(1, max |reference|).

    ``conditioning`` maps the name of an output of unit 3-vectors, (..., 3), to the (...,) norms
    they were normalised from: their differences are weighted by ``min(1, norm)`` (``abs``; the
    unweighted maximum is kept as ``abs_unweighted``), because normalising a nearly zero vector
    multiplies float rounding by ``1 / norm`` in any backend.
    """
    conditioning = conditioning or {}
    result = {}
    for name, ref, value in zip(names, reference, got, strict=True):
        r = ref.detach().float().cpu().numpy()
        if r.shape != value.shape:
            raise ExportError(f"ONNX output {name} has shape {value.shape}, torch {r.shape}")
        entry = {"scale": max(1.0, float(np.abs(r).max(initial=0.0)))}
        diff = np.abs(value - r)
        entry["abs"] = float(diff.max()) if r.size else 0.0
        if name in conditioning and r.size:
            entry["abs_unweighted"] = entry["abs"]
            weight = np.minimum(1.0, conditioning[name])
            entry["abs"] = float((diff.max(axis=-1) * weight).max())
        result[name] = entry
    return result


def _check_tolerance(label: str, diffs: Mapping[str, Mapping[str, float]], atol: float) -> None:
    bad = {k: v for k, v in diffs.items() if not v["abs"] <= atol * v["scale"]}
    if bad:
        worst = ", ".join(
            f"{k}: {v['abs']:.3g} > {atol:g} x {v['scale']:.3g}" for k, v in bad.items()
        )
        raise ExportError(f"{label}: onnxruntime differs from torch beyond the tolerance ({worst})")


def _scale_prior(net: SceneGraspNet) -> list[float] | None:
    """The network's fitted scale references per class (``None`` when it has none)."""
    return [float(v) for v in net.scale_prior] if net.uses_scale_prior else None


def _verify(predictor: Predictor, directory: Path, sizes: Sequence[tuple[int, int]],
            counts: Sequence[int], atol: float) -> dict[str, Any]:  # fmt: skip
    checks: dict[str, Any] = {}
    generator = torch.Generator().manual_seed(0)
    net_session = open_session(directory / SCENE_NET_FILE)
    for h, w in sizes:
        rgb = torch.rand(1, 3, h, w, generator=generator)
        depth = 0.4 + torch.rand(1, 1, h, w, generator=generator)
        with torch.inference_mode():
            reference = _NetGraph(predictor.net)(rgb, depth)  # type: ignore[arg-type]
        names = net_outputs(predictor.net.config)
        got = net_session.run(list(names), {"rgb": rgb.numpy(), "depth": depth.numpy()})
        diffs = max_differences(reference, got, names)
        _check_tolerance(f"scene network at {h}x{w}", diffs, atol)
        checks[f"scene_net_{h}x{w}"] = diffs
    decoder_session = open_session(directory / DECODER_FILE)
    e = int(predictor.autoencoder.config.embedding_dim)
    for k in counts:
        embedding = torch.randn(k, e, generator=generator)
        scale = 0.05 + 0.3 * torch.rand(k, generator=generator)
        category = torch.randint(1, 7, (k,), generator=generator)
        feeds = {"embedding": embedding.numpy(), "scale": scale.numpy()}
        with_category = "category" in decoder_inputs(predictor.autoencoder)
        if with_category:
            feeds["category"] = category.numpy()
        with torch.inference_mode():
            reference = _DecoderGraph(predictor.autoencoder)(  # type: ignore[arg-type]
                embedding, scale, category if with_category else None
            )
            raw = predictor.autoencoder.decoder.raw(embedding, scale)  # type: ignore[attr-defined]
            norms = gram_schmidt_norms(raw[..., 4:7], raw[..., 7:10])
        got = decoder_session.run(list(DECODER_OUTPUTS), feeds)
        conditioning = {"baseline": norms[0].numpy(), "approach": norms[1].numpy()}
        diffs = max_differences(reference, got, DECODER_OUTPUTS, conditioning)
        _check_tolerance(f"shape decoder with K={k}", diffs, atol)
        checks[f"decoder_k{k}"] = diffs
    return checks


def export_predictor(
    predictor: Predictor,
    out_dir: str | os.PathLike[str],
    *,
    height: int = 480,
    width: int = 640,
    opset: int = DEFAULT_OPSET,
    atol: float = 1e-4,
    check_sizes: Sequence[tuple[int, int]] | None = None,
    check_counts: Sequence[int] = (1, 10),
    source: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Export a torch :class:`~scenegrasp.inference.predictor.Predictor` into ``out_dir``.

    Writes :data:`SCENE_NET_FILE`, :data:`DECODER_FILE`, checks them (module docstring; sizes
    default to the export size and half of it rounded to 32) and writes :data:`MANIFEST_FILE`
    last, atomically. Returns the manifest.
    """
    import onnx
    import onnxruntime

    from scenegrasp.models.scene_net.network import SceneGraspNet

    if not isinstance(predictor.net, SceneGraspNet):
        raise ExportError("only a torch predictor can be exported (this one runs on onnxruntime)")
    directory = Path(out_dir)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / MANIFEST_FILE).unlink(missing_ok=True)
    export_scene_net(predictor.net, directory / SCENE_NET_FILE, height, width, opset)
    export_decoder(predictor.autoencoder, directory / DECODER_FILE, opset)  # type: ignore[arg-type]
    if check_sizes is None:
        half = (max(32, height // 64 * 32), max(32, width // 64 * 32))
        check_sizes = [(height, width), half]
    checks = _verify(predictor, directory, check_sizes, check_counts, atol)
    camera = predictor.train_camera
    manifest = {
        "format_version": EXPORT_FORMAT_VERSION,
        "scene_net": SCENE_NET_FILE,
        "shape_decoder": DECODER_FILE,
        "net_config": dataclasses.asdict(predictor.net.config),
        "scale_prior": _scale_prior(predictor.net),
        "decoder": {
            "embedding_dim": int(predictor.autoencoder.config.embedding_dim),
            "max_width": float(predictor.autoencoder.decoder.max_width),  # type: ignore[attr-defined]
        },
        "train_camera": None if camera is None else camera.to_mapping(),
        "decode": predictor.decode_settings(),
        "export_size": [height, width],
        "opset": opset,
        "tolerance": {"atol": atol, "rule": "max|onnx - torch| <= atol * max(1, max|torch|)"},
        "checks": checks,
        "source": dict(source or {}),
        "versions": {
            "torch": torch.__version__,
            "onnx": onnx.__version__,
            "onnxruntime": onnxruntime.__version__,
            "python": platform.python_version(),
        },
    }
    write_json_atomic(directory / MANIFEST_FILE, manifest)
    return manifest
