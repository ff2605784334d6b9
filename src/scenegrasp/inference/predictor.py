"""The two-stage model on one RGB-D image: objects with pose, shape and grasps (REFERENCE 1, 5).

::

    predictor = Predictor.from_checkpoint("stage2.ckpt", "stage1.ckpt")   # shape ckpt optional
    objects = predictor.predict(rgb, depth, K)       # list[InferenceObject], best score first
    frame = to_frame_prediction("scene_1/0042", objects)   # for ``scenegrasp eval``

One network pass, then one batched stage-1 decoder pass for all detected objects. The inputs
it accepts and how it handles a camera other than the training one:
docs/stage2.md#predictor-inputs-and-cameras.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from scenegrasp.config import dataclass_from_config
from scenegrasp.encoding.pose_anchor import PoseAnchor
from scenegrasp.inference.depth_refine import DepthRefineConfig, refine_objects
from scenegrasp.inference.grasp_filter import GraspFilterConfig, filter_grasps
from scenegrasp.inference.inputs import (
    FLOAT_DEPTH_MM_SUSPECT,
    InputError,
    check_intrinsics,
    prepare_depth,
    prepare_rgb,
)
from scenegrasp.inference.results import InferenceObject, _to_numpy, to_frame_prediction
from scenegrasp.inference.training_camera import TrainingCamera, training_camera_from_checkpoint
from scenegrasp.models.scene_module import load_scene_net
from scenegrasp.models.scene_net.decode import ShapeDecoder, decode_scene
from scenegrasp.models.scene_net.network import (
    CELL_OUTPUTS,
    CELL_STRIDE,
    SIZE_DIVISOR,
    SceneGraspNetConfig,
)
from scenegrasp.models.shape_grasp_module import (
    load_shapegrasp_checkpoint,
)
from scenegrasp.nocs.virtual_camera import virtual_to_original, warp_to_virtual

__all__ = [
    "FLOAT_DEPTH_MM_SUSPECT",
    "FOCAL_TOLERANCE",
    "InferenceObject",
    "InputError",
    "Predictor",
    "PreparedInput",
    "TrainingCamera",
    "check_intrinsics",
    "prepare_depth",
    "prepare_rgb",
    "to_frame_prediction",
]

log = logging.getLogger(__name__)


#: Relative focal-length difference to the training camera above which a warning is logged.
FOCAL_TOLERANCE = 0.05


class SceneNetwork(Protocol):
    """What the predictor needs of the scene network: the torch
    :class:`~scenegrasp.models.scene_net.network.SceneGraspNet` or its onnxruntime session
    (:class:`~scenegrasp.inference.onnx_backend.OnnxSceneNet`)."""

    config: SceneGraspNetConfig

    def __call__(self, rgb: Tensor, depth: Tensor) -> Mapping[str, Tensor]: ...

    def pose_decoding(self, depth: Tensor, intrinsics: Tensor) -> PoseAnchor | None: ...


class ShapeModel(ShapeDecoder, Protocol):
    """The stage-1 decoder as the predictor uses it (``decode`` and ``config.embedding_dim``)."""

    @property
    def config(self) -> Any: ...


@dataclass
class PreparedInput:
    """An image made ready for the network.

    Attributes:
        rgb: (h, w, 3) float32 [0, 1] and ``depth`` (h, w) float32 m, in the network's camera
            (the virtual camera, or the original one).
        to_original: (2, 3) affine map of network pixels (u', v', 1) to original pixels (u, v).
        original_shape: (H, W) of the input image.
        resampled: whether the virtual-camera resampling was applied.
        K: (3, 3) intrinsics of the network's image (the training camera when resampled).
    """

    rgb: np.ndarray
    depth: np.ndarray
    to_original: np.ndarray
    original_shape: tuple[int, int]
    resampled: bool
    K: np.ndarray


def _pad_to(x: Tensor, divisor: int) -> Tensor:
    """(B, C, h, w) -> zero-padded at the bottom / right to multiples of ``divisor``."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % divisor, (-w) % divisor
    return F.pad(x, (0, pw, 0, ph)) if ph or pw else x


def _crop_outputs(outputs: Mapping[str, Tensor], h: int, w: int) -> dict[str, Tensor]:
    """Crop the padded maps back to an (h, w) image (cell maps to ceil(h / 8) x ceil(w / 8))."""
    ch, cw = math.ceil(h / CELL_STRIDE), math.ceil(w / CELL_STRIDE)
    return {k: (v[..., :ch, :cw] if k in CELL_OUTPUTS else v[..., :h, :w])
            for k, v in outputs.items()}  # fmt: skip


class Predictor:
    """Stage-2 network + stage-1 decoder; see the module docstring for the camera rule.

    Args:
        net: the scene network (a torch module is put in eval mode on ``device``; or its
            onnxruntime session, :meth:`from_onnx`); ``autoencoder``: the stage-1 AE (its
            ``decode``), torch or onnxruntime; their embedding sizes must agree.
        train_camera: the training camera, or ``None`` (padding only).
        resample: resample into the training camera when it is known.
        heatmap_threshold, min_distance, max_peaks, class_window: peak finding
            (:func:`~scenegrasp.models.scene_net.decode.find_peaks`, ``window_class``).
        centre_nms: drop detections whose 3D centre another, higher-scoring one of the same
            class overlaps (:func:`~scenegrasp.models.scene_net.decode.centre_suppression`;
            0: off).
        gs_threshold: keep grasps with success above this.
        device: where the networks run.
        channels_last: run a torch network in channels-last memory format (usually faster
            for convolutions on CPU; ``scenegrasp bench predict channels_last=...`` measures
            it); ignored for onnxruntime.
        refine: move each object's decoded surface onto the observed depth
            (:mod:`~scenegrasp.inference.depth_refine`): a :class:`DepthRefineConfig` or its
            fields as a mapping; ``None``: its defaults (off).
        grasp_filter: drop the grasps whose hand would hit the observed depth
            (:mod:`~scenegrasp.inference.grasp_filter`), after the refinement; a
            :class:`GraspFilterConfig` or a mapping; ``None``: off.
    """

    def __init__(
        self,
        net: SceneNetwork,
        autoencoder: ShapeModel,
        *,
        train_camera: TrainingCamera | None = None,
        resample: bool = True,
        heatmap_threshold: float = 0.5,
        min_distance: int = 10,
        max_peaks: int = 50,
        class_window: int = 2,
        centre_nms: float = 0.5,
        gs_threshold: float = 0.5,
        device: str | torch.device = "cpu",
        channels_last: bool = True,
        refine: DepthRefineConfig | Mapping[str, Any] | None = None,
        grasp_filter: GraspFilterConfig | Mapping[str, Any] | None = None,
    ) -> None:
        e_net, e_ae = int(net.config.embedding_dim), int(autoencoder.config.embedding_dim)
        if e_net != e_ae:
            raise InputError(
                f"the scene network predicts {e_net}-d embeddings but the shape decoder takes "
                f"{e_ae}-d ones: use the stage-1 checkpoint the stage-2 targets were made with"
            )
        self.device = torch.device(device)
        self.channels_last = bool(channels_last) and isinstance(net, torch.nn.Module)
        if isinstance(net, torch.nn.Module):
            net = net.to(self.device).eval()
            if self.channels_last:
                net = net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        if isinstance(autoencoder, torch.nn.Module):
            autoencoder = autoencoder.to(self.device).eval()
        self.net = net
        self.autoencoder = autoencoder
        self.train_camera = train_camera
        self.resample = bool(resample)
        self.heatmap_threshold = float(heatmap_threshold)
        self.min_distance = int(min_distance)
        self.max_peaks = int(max_peaks)
        self.class_window = int(class_window)
        self.centre_nms = float(centre_nms)
        self.gs_threshold = float(gs_threshold)
        self.refine = dataclass_from_config(DepthRefineConfig, refine, "refine")
        self.grasp_filter = dataclass_from_config(GraspFilterConfig, grasp_filter, "grasp_filter")

    @property
    def post_processing(self) -> dict[str, dict[str, Any]]:
        """The settings of the steps after decoding, as recorded beside predictions."""
        return {
            "refine": dataclasses.asdict(self.refine),
            "grasp_filter": dataclasses.asdict(self.grasp_filter),
        }

    @classmethod
    def from_checkpoint(
        cls,
        scene_ckpt: str | os.PathLike[str],
        shape_ckpt: str | os.PathLike[str] | None = None,
        device: str | torch.device = "cpu",
        *,
        train_camera: TrainingCamera | None = None,
        **kwargs: Any,
    ) -> Predictor:
        """Load the stage-2 network and the stage-1 AE (``shape_ckpt``, else the stage-2
        hyper-parameter ``shape_checkpoint``). Peak-finding defaults come from the stage-2
        hyper-parameter ``decode``; ``kwargs`` (``heatmap_threshold``, ...) override them.
        ``train_camera`` defaults to the one the checkpoint saved (else the training scene
        root's manifest; :func:`training_camera_from_checkpoint`)."""
        source = str(scene_ckpt)
        net, ckpt = load_scene_net(scene_ckpt)
        hparams = ckpt.get("hyper_parameters") or {}
        shape = shape_ckpt if shape_ckpt is not None else hparams.get("shape_checkpoint")
        if shape is None:
            raise InputError(
                f"no stage-1 checkpoint: {source} names none (hyper-parameter "
                "shape_checkpoint); pass shape_checkpoint=<stage-1 .ckpt>"
            )
        if not Path(str(shape)).is_file():
            raise InputError(f"stage-1 checkpoint not found: {shape}")
        autoencoder = load_shapegrasp_checkpoint(shape).model
        decode = dict(hparams.get("decode") or {})
        defaults: dict[str, Any] = {}
        if "threshold" in decode:
            defaults["heatmap_threshold"] = decode["threshold"]
        for key in ("min_distance", "max_peaks", "class_window", "centre_nms"):
            if key in decode:
                defaults[key] = decode[key]
        camera = train_camera if train_camera is not None else training_camera_from_checkpoint(ckpt)
        return cls(net, autoencoder, train_camera=camera, device=device, **{**defaults, **kwargs})

    @classmethod
    def from_onnx(
        cls,
        directory: str | os.PathLike[str],
        *,
        threads: int | None = None,
        runtime: str = "onnxruntime",
        precision: str = "fp32",
        train_camera: TrainingCamera | None = None,
        **kwargs: Any,
    ) -> Predictor:
        """The predictor on onnxruntime or OpenVINO (``runtime``) from a ``scenegrasp export``
        folder (its ``export.json``: network config, training camera and peak-finding settings
        of the exported predictor; ``kwargs`` override the settings). ``precision``: ``fp32``,
        or ``int8`` for the quantised scene network of an export made with
        ``precision=int8``. ``threads``: intra-op threads (``None``: one per core)."""
        from scenegrasp.inference.onnx_backend import load_onnx_networks

        net, decoder, manifest = load_onnx_networks(directory, threads, runtime, precision)
        saved = manifest.get("train_camera")
        camera = train_camera
        if camera is None and isinstance(saved, Mapping):
            camera = TrainingCamera.from_mapping(saved)
        settings = {**dict(manifest.get("decode") or {}), **kwargs}
        return cls(net, decoder, train_camera=camera, **settings)

    def decode_settings(self) -> dict[str, Any]:
        """The peak-finding and grasp settings (keyword arguments of this class)."""
        return {
            "resample": self.resample,
            "heatmap_threshold": self.heatmap_threshold,
            "min_distance": self.min_distance,
            "max_peaks": self.max_peaks,
            "class_window": self.class_window,
            "centre_nms": self.centre_nms,
            "gs_threshold": self.gs_threshold,
        }

    # ---------------------------------------------------------------------------------------
    def prepare(
        self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray | Sequence[Sequence[float]]
    ) -> PreparedInput:
        """Check the inputs and bring them into the network's camera (module docstring)."""
        image = prepare_rgb(rgb)
        metres = prepare_depth(depth)
        if image.shape[:2] != metres.shape:
            raise InputError(
                f"rgb is {image.shape[:2]} but depth is {metres.shape} (H, W): they must be the "
                "same size (registered to the same camera)"
            )
        shape = (int(metres.shape[0]), int(metres.shape[1]))
        Kc = check_intrinsics(K, shape)
        train = self.train_camera
        if train is None or not self.resample:
            if train is not None:
                self._warn_focal(Kc, train)
            identity = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
            return PreparedInput(image, metres, identity, shape, False, Kc)
        to_original = virtual_to_original(Kc, train.K)
        same = shape == (train.height, train.width) and np.allclose(to_original, np.eye(2, 3))
        if same:
            return PreparedInput(image, metres, np.eye(2, 3), shape, False, Kc)
        size = (train.width, train.height)
        warped_rgb = warp_to_virtual(image, to_original, size, linear=True, fill=0)
        warped_depth = warp_to_virtual(metres, to_original, size, linear=False, fill=0)
        return PreparedInput(
            np.clip(warped_rgb, 0.0, 1.0), warped_depth, to_original, shape, True, train.K
        )

    @staticmethod
    def _warn_focal(K: np.ndarray, train: TrainingCamera) -> None:
        ratios = (K[0, 0] / train.K[0, 0], K[1, 1] / train.K[1, 1])
        if max(abs(r - 1.0) for r in ratios) > FOCAL_TOLERANCE:
            log.warning(
                "focal lengths (%.1f, %.1f) differ by more than %d%% from the training camera's "
                "(%.1f, %.1f) and resampling is off: translations and scales may be biased",
                K[0, 0], K[1, 1], round(100 * FOCAL_TOLERANCE), train.K[0, 0], train.K[1, 1],
            )  # fmt: skip

    def network_inputs(self, prepared: PreparedInput) -> tuple[Tensor, Tensor]:
        """A prepared image as the network takes it: (1, 3, H', W') RGB and (1, 1, H', W')
        depth on the device, zero-padded to multiples of 32 (also the quantiser's calibration
        frames, :mod:`~scenegrasp.inference.quantize`)."""
        rgb = torch.from_numpy(np.ascontiguousarray(prepared.rgb)).permute(2, 0, 1)[None]
        depth = torch.from_numpy(np.ascontiguousarray(prepared.depth))[None, None]
        rgb = _pad_to(rgb.to(self.device), SIZE_DIVISOR)
        depth = _pad_to(depth.to(self.device), SIZE_DIVISOR)
        if self.channels_last:
            rgb = rgb.contiguous(memory_format=torch.channels_last)
            depth = depth.contiguous(memory_format=torch.channels_last)
        return rgb, depth

    def network_outputs(self, prepared: PreparedInput) -> dict[str, Tensor]:
        """The network's maps for a prepared image (padded to 32, cropped back), batch 1."""
        rgb, depth = self.network_inputs(prepared)
        h, w = prepared.depth.shape
        with torch.inference_mode():
            outputs = self.net(rgb, depth)
        return _crop_outputs(outputs, h, w)

    def _anchor(self, prepared: PreparedInput, outputs: Mapping[str, Tensor]) -> PoseAnchor | None:
        """What an anchored pose field is decoded against: the network's input depth and K."""
        device = outputs["pose"].device
        depth = torch.from_numpy(np.ascontiguousarray(prepared.depth, dtype=np.float32))
        return self.net.pose_decoding(
            depth[None, None].to(device), torch.from_numpy(np.asarray(prepared.K, dtype=np.float32))
        )

    def predict(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        K: np.ndarray | Sequence[Sequence[float]],
        timings: dict[str, float] | None = None,
    ) -> list[InferenceObject]:
        """(H, W, 3) RGB, (H, W) depth, (3, 3) K -> the objects, best score first.

        One network pass and one batched decoder pass; see the module docstring. ``timings``,
        when given, receives the seconds of each stage: ``prepare`` (checks, resampling),
        ``network``, ``peaks`` (peak finding and reading the cells), ``decode`` (the stage-1
        decoder), ``transforms`` (camera-frame points and grasp poses, to numpy), ``refine``
        (the depth refinement, when on), ``grasp_filter`` (when on).
        """
        lap = _stage_clock(timings)
        prepared = self.prepare(rgb, depth, K)
        lap("prepare")
        outputs = self.network_outputs(prepared)
        lap("network")
        return self.objects_from_outputs(prepared, outputs, lap)

    def objects_from_outputs(
        self,
        prepared: PreparedInput,
        outputs: Mapping[str, Tensor],
        lap: Callable[[str], None] | None = None,
    ) -> list[InferenceObject]:
        """The second half of :meth:`predict`: the objects of a prepared image's network maps
        (peaks, decoding, transforms, refinement, grasp filter), best score first. ``lap``:
        the stage clock of :meth:`predict` (``None``: untimed)."""
        lap = lap or _stage_clock(None)
        with torch.inference_mode():
            decoded = decode_scene(
                outputs,
                self.autoencoder,
                representation=self.net.config.rotation,
                threshold=self.heatmap_threshold,
                min_distance=self.min_distance,
                max_peaks=self.max_peaks,
                gs_threshold=self.gs_threshold,
                class_window=self.class_window,
                lap=lap,
                centre_nms=self.centre_nms,
                anchor=self._anchor(prepared, outputs),
            )[0]
        objects = [_to_numpy(o, prepared.to_original) for o in decoded]
        if objects:
            lap("transforms")
        if objects and self.refine.mode != "none":
            # the network's camera shares the original's centre and axes: same 3D frame
            objects = refine_objects(objects, prepared.depth, prepared.K, self.refine)
            lap("refine")
        if objects and self.grasp_filter.mode != "none":
            objects = filter_grasps(objects, prepared.depth, prepared.K, self.grasp_filter)
            lap("grasp_filter")
        return sorted(objects, key=lambda o: -o.score)


def _stage_clock(timings: dict[str, float] | None) -> Callable[[str], None]:
    """``lap(stage)`` adds the seconds since the previous lap to ``timings[stage]``."""
    last = [time.perf_counter()]

    def lap(stage: str) -> None:
        now = time.perf_counter()
        if timings is not None:
            timings[stage] = timings.get(stage, 0.0) + now - last[0]
        last[0] = now

    return lap
