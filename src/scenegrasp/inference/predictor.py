"""The two-stage model on one RGB-D image: objects with pose, shape and grasps (REFERENCE 1, 5).

::

    predictor = Predictor.from_checkpoint("stage2.ckpt", "stage1.ckpt")   # shape ckpt optional
    objects = predictor.predict(rgb, depth, K)       # list[InferenceObject], best score first
    frame = to_frame_prediction("scene_1/0042", objects)   # for ``scenegrasp eval``

One network pass, then ONE batched stage-1 decoder pass for all detected objects
(:func:`~scenegrasp.models.scene_net.decode.decode_scene`).

**Inputs** (checked, :class:`InputError` naming the argument and the rule): ``rgb`` (H, W, 3)
uint8 (or float in [0, 1], finite), not empty; ``depth`` (H, W) the same size: the dtype is the
unit setting: ``uint16`` is millimetres, a float array is metres, 0 = no reading. Refused: a
depth with no reading at all (all zero), NaN / inf / negative depth (write 0 for no reading), a
float depth whose valid (> 0) median exceeds :data:`FLOAT_DEPTH_MM_SUSPECT` (20 m: millimetres
given as metres), a uint16 depth whose readings are all below
:data:`~scenegrasp.nocs.io.METRES_SUSPECT_MM` (20 mm: metres given as millimetres). ``K``
(3, 3) finite, positive focal lengths, last row ``[0, 0, 1]``, principal point inside the image
(:func:`~scenegrasp.nocs.io.intrinsics_problem`). The checks are O(1) plus a min and a max
over the depth and a median over a 1/16 subsample of it (under 1 ms at 640x480).

**Camera handling.** The network was trained at one intrinsics ``K_train`` and image size
(:class:`TrainingCamera`; :meth:`Predictor.from_checkpoint` reads it from the training scene
root's ``manifest.json`` when the checkpoint names it, or takes it as an argument):

* *known training camera* (``resample=True``, the default): the image is resampled into a
  *virtual camera* with ``K_train`` and the training size: virtual pixel ``(u', v')`` takes the
  original pixel ``u = cx + (u' - cx_t) fx / fx_t``, ``v = cy + (v' - cy_t) fy / fy_t`` (bilinear
  for RGB, nearest for depth, 0 outside: a scale by ``f / f_train`` and a crop / pad;
  :mod:`scenegrasp.nocs.virtual_camera`, which ``data.camera`` uses for training frames). Both
  cameras share the optical centre and axes, so a virtual pixel sees the same ray and the same
  z-depth: the predicted translations, points and grasp poses are exact in the ORIGINAL camera
  frame; only pixel quantities (the peaks) are mapped back by the inverse 2D map. A training
  size not divisible by 32 is zero-padded (bottom / right) for the network and cropped back.
* *unknown training camera* (or ``resample=False``): the image is zero-padded at the bottom and
  right to the next multiple of 32 and the output maps are cropped back, so every pixel keeps
  its coordinates. When the training camera is known but not used, a focal length more than
  :data:`FOCAL_TOLERANCE` (5 %) away from the training one logs a warning (the network's
  translation and scale estimates assume the training focal length).
"""

from __future__ import annotations

import dataclasses
import json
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

from scenegrasp.config import ScenegraspError, dataclass_from_config
from scenegrasp.encoding.pose_anchor import PoseAnchor
from scenegrasp.inference.depth_refine import DepthRefineConfig, refine_objects
from scenegrasp.inference.grasp_filter import GraspFilterConfig, filter_grasps
from scenegrasp.models.scene_module import load_scene_net
from scenegrasp.models.scene_net.decode import ObjectPrediction, ShapeDecoder, decode_scene
from scenegrasp.models.scene_net.network import (
    CELL_OUTPUTS,
    CELL_STRIDE,
    SIZE_DIVISOR,
    SceneGraspNetConfig,
)
from scenegrasp.models.shape_grasp_module import (
    CHECKPOINT_KEY,
    load_shapegrasp_checkpoint,
)
from scenegrasp.nocs.io import METRES_SUSPECT_MM, intrinsics_problem
from scenegrasp.nocs.virtual_camera import virtual_to_original, warp_to_virtual
from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.predictions import (
    FramePrediction,
    Grasps,
    PredictedObject,
    validate_objects,
)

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

#: A float depth whose valid median is above this (m) is taken for millimetres and refused.
FLOAT_DEPTH_MM_SUSPECT = 20.0
#: Relative focal-length difference to the training camera above which a warning is logged.
FOCAL_TOLERANCE = 0.05
#: Smallest canonical box extent given to the evaluation format (it needs sizes > 0).
MIN_SIZE = 1e-6


class InputError(ScenegraspError, ValueError):
    """An image, depth map, intrinsics or checkpoint the predictor cannot use."""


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


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def prepare_rgb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8, or float in [0, 1] -> (H, W, 3) float32 in [0, 1]."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise InputError(f"rgb must have shape (H, W, 3), got {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(f"rgb is an empty image (shape {arr.shape}): check the image file")
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(f"rgb must be uint8 or float in [0, 1], got dtype {arr.dtype}")
    if not np.isfinite(arr).all():
        raise InputError("rgb has NaN or inf values (a float rgb must be finite, in [0, 1])")
    if arr.min(initial=0.0) < 0.0 or arr.max(initial=0.0) > 1.0:
        raise InputError("a float rgb must lie in [0, 1] (pass uint8 for 0-255 values)")
    return arr.astype(np.float32)


def prepare_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth -> float32 metres, 0 = no reading.

    ``uint16`` is read as millimetres (readings all below
    :data:`~scenegrasp.nocs.io.METRES_SUSPECT_MM` are refused as metres); a float array as
    metres (a valid median above :data:`FLOAT_DEPTH_MM_SUSPECT` is refused as millimetres).
    NaN, inf and negative values are refused (write 0 where there is no reading), and so is a
    depth without any reading (all zero). A trailing singleton channel is dropped. Cost: a min
    and a max over the depth (a max only for uint16) and a median over every 4th row and
    column (over every valid pixel when that sample has none).
    """
    arr = np.asarray(depth)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if arr.ndim != 2:
        raise InputError(f"depth must have shape (H, W), got {arr.shape}")
    if arr.size == 0:
        raise InputError(f"depth is an empty image (shape {arr.shape}): check the depth file")
    no_reading = (
        "depth is all zero (no reading in any pixel): check the units (uint16 millimetres or "
        "float metres) and the depth file"
    )
    if arr.dtype == np.uint16:
        top = int(arr.max())
        if top == 0:
            raise InputError(no_reading)
        if top < METRES_SUSPECT_MM:
            raise InputError(
                f"uint16 depth is read as millimetres, but its largest reading is {top}: this "
                "looks like metres (pass float metres, or multiply by 1000)"
            )
        return arr.astype(np.float32) / 1000.0
    if not np.issubdtype(arr.dtype, np.floating):
        raise InputError(
            f"depth must be uint16 (millimetres) or float (metres), got dtype {arr.dtype}"
        )
    low, high = float(arr.min()), float(arr.max())  # NaN propagates through both
    if not (math.isfinite(low) and math.isfinite(high)):
        raise InputError("depth has NaN or inf values (use 0 for pixels without a reading)")
    if low < 0:
        raise InputError(
            f"depth has negative values (min {low:g}; use 0 for pixels without a reading)"
        )
    if high == 0:
        raise InputError(no_reading)
    sample = arr[::4, ::4]
    valid = sample[sample > 0]
    if valid.size == 0:
        valid = arr[arr > 0]
    median = float(np.median(valid))
    if median > FLOAT_DEPTH_MM_SUSPECT:
        raise InputError(
            f"float depth is read as metres, but its median is {median:g}: "
            "this looks like millimetres (divide by 1000, or pass a uint16 array)"
        )
    return arr.astype(np.float32)


def check_intrinsics(
    K: np.ndarray | Sequence[Sequence[float]], shape: tuple[int, int] | None = None
) -> np.ndarray:
    """(3, 3) pinhole K, finite, ``fx, fy > 0``, last row ``[0, 0, 1]`` (and, for an ``(H, W)``
    image ``shape``, the principal point inside it) -> float64 copy."""
    problem = intrinsics_problem(K, shape, "intrinsics K")
    if problem is not None:
        raise InputError(problem)
    return np.array(K, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Cameras
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainingCamera:
    """The camera the network was trained with: (3, 3) ``K`` and the image ``height, width``."""

    K: np.ndarray
    height: int
    width: int

    @classmethod
    def from_mapping(cls, value: Mapping[str, Any]) -> TrainingCamera:
        """From ``{fx, fy, cx, cy, width, height}`` (the scene generator's ``intrinsics``)."""
        fx, fy, cx, cy = (float(value[k]) for k in ("fx", "fy", "cx", "cy"))
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(check_intrinsics(K), int(value["height"]), int(value["width"]))

    def to_mapping(self) -> dict[str, float | int]:
        """The inverse of :meth:`from_mapping`."""
        K = self.K
        return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
                "cy": float(K[1, 2]), "width": self.width, "height": self.height}  # fmt: skip


def _find_intrinsics(value: Any) -> Mapping[str, Any] | None:
    """The first ``intrinsics`` mapping with fx, fy, cx, cy, width, height in a nested config."""
    keys = {"fx", "fy", "cx", "cy", "width", "height"}
    if isinstance(value, Mapping):
        found = value.get("intrinsics")
        if isinstance(found, Mapping) and keys <= set(found):
            return found
        for child in value.values():
            hit = _find_intrinsics(child)
            if hit is not None:
                return hit
    return None


def training_camera_from_checkpoint(ckpt: Mapping[str, Any]) -> TrainingCamera | None:
    """The training camera saved in the checkpoint (``train_camera``: the first training
    batch's), else the one in the scene root's ``manifest.json`` named by the checkpoint's run
    config (``data.root``; checkpoints of older versions), else ``None``."""
    entry = ckpt.get(CHECKPOINT_KEY)
    saved = entry.get("train_camera") if isinstance(entry, Mapping) else None
    if isinstance(saved, Mapping):
        try:
            return TrainingCamera.from_mapping(saved)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"the checkpoint's train_camera is unusable: {exc}") from exc
    run = entry.get("run_config") if isinstance(entry, Mapping) else None
    data = run.get("data") if isinstance(run, Mapping) else None
    root = data.get("root") if isinstance(data, Mapping) else None
    if not root:
        return None
    manifest = Path(str(root)) / "manifest.json"
    try:
        found = _find_intrinsics(json.loads(manifest.read_text()).get("config"))
        return None if found is None else TrainingCamera.from_mapping(found)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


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


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------


@dataclass
class InferenceObject:
    """One predicted object in the ORIGINAL camera frame (numpy, metres).

    Attributes:
        class_id: NOCS id 1..6; ``score``: heatmap peak value in [0, 1].
        rotation: (3, 3) canonical -> camera, det +1; ``translation`` (3,);
            ``p_cam = t + R (scale p_canonical)``; ``scale``: bbox diagonal (m).
        size: (3,) canonical box extents of the decoded shape (unit-diagonal units; the metric
            box is ``scale * size``), as :class:`~scenegrasp.predictions.
            PredictedObject`.
        points: (N, 3) float32 decoded surface points, camera frame; ``points_canonical`` the
            same in the canonical frame; ``point_grasp_success`` (N,) their grasp success.
        grasp_poses: (G, 4, 4) float32 grasp poses (camera frame) with success above the
            threshold, sorted by ``grasp_scores`` (G,) descending; ``grasp_widths`` (G,) m.
        peak_uv: (2,) the heatmap peak (u, v) in original-image pixels.
    """

    class_id: int
    score: float
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    size: np.ndarray
    points: np.ndarray
    points_canonical: np.ndarray
    point_grasp_success: np.ndarray
    grasp_poses: np.ndarray
    grasp_widths: np.ndarray
    grasp_scores: np.ndarray
    peak_uv: np.ndarray

    @property
    def category(self) -> str:
        cat = ID_TO_CATEGORY.get(self.class_id)
        return cat.name if cat is not None else f"class_{self.class_id}"

    @property
    def metric_size(self) -> np.ndarray:
        """(3,) the 3D box's extents in metres."""
        return self.scale * self.size


def canonical_box_size(points: np.ndarray) -> np.ndarray:
    """(3,) canonical box extents of decoded (N, 3) canonical points, scaled to a unit diagonal.

    The canonical frame is unit-diagonal by definition (the metric box is ``scale x size``, and
    the scale head is trained on the box diagonal), so only the proportions of the decoded
    shape's extents are used: a decoder that scatters a few points outside the object would
    otherwise inflate the box the evaluation scores. No points: the unit-diagonal cube.
    """
    if len(points) == 0:
        return np.full(3, 1.0 / math.sqrt(3.0))
    extent = np.maximum(points.max(axis=0) - points.min(axis=0), MIN_SIZE)
    return np.maximum(extent / np.linalg.norm(extent), MIN_SIZE)


def _to_numpy(obj: ObjectPrediction, to_original: np.ndarray) -> InferenceObject:
    canonical = obj.points_canonical.detach().float().cpu().numpy()
    size = canonical_box_size(canonical)
    v, u = (float(x) for x in obj.peak.cpu())
    peak = to_original @ np.array([u, v, 1.0])
    return InferenceObject(
        class_id=int(obj.class_id),
        score=float(obj.score),
        rotation=obj.rotation.detach().double().cpu().numpy(),
        translation=obj.translation.detach().double().cpu().numpy(),
        scale=float(obj.scale),
        size=size.astype(np.float64),
        points=obj.points.detach().float().cpu().numpy(),
        points_canonical=canonical,
        point_grasp_success=obj.point_grasp_success.detach().float().cpu().numpy(),
        grasp_poses=obj.grasp_poses.detach().float().cpu().numpy(),
        grasp_widths=obj.grasp_width.detach().float().cpu().numpy(),
        grasp_scores=obj.grasp_success.detach().float().cpu().numpy(),
        peak_uv=peak,
    )


def to_frame_prediction(frame_id: str, objects: Sequence[InferenceObject]) -> FramePrediction:
    """The objects as one :class:`FramePrediction` (``scenegrasp eval``'s format), validated."""
    converted = [
        PredictedObject(
            class_id=o.class_id,
            score=float(np.clip(o.score, 0.0, 1.0)),
            rotation=o.rotation,
            translation=o.translation,
            scale=o.scale,
            size=np.maximum(o.size, MIN_SIZE),
            points=o.points,
            points_canonical=o.points_canonical,
            grasps=Grasps(
                o.grasp_poses, np.maximum(o.grasp_widths, 0.0), np.clip(o.grasp_scores, 0.0, 1.0)
            ),
        )
        for o in objects
    ]
    validate_objects(frame_id, converted, source="predictor")
    return FramePrediction(str(frame_id), converted)


# --------------------------------------------------------------------------------------------
# The predictor
# --------------------------------------------------------------------------------------------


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
        train_camera: TrainingCamera | None = None,
        **kwargs: Any,
    ) -> Predictor:
        """The predictor on onnxruntime from a ``scenegrasp export`` folder (its
        ``export.json``: network config, training camera and peak-finding settings of the
        exported predictor; ``kwargs`` override the settings). ``threads``: onnxruntime
        intra-op threads (``None``: one per core)."""
        from scenegrasp.inference.onnx_backend import load_onnx_networks

        net, decoder, manifest = load_onnx_networks(directory, threads)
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

    def network_outputs(self, prepared: PreparedInput) -> dict[str, Tensor]:
        """The network's maps for a prepared image (padded to 32, cropped back), batch 1."""
        rgb = torch.from_numpy(np.ascontiguousarray(prepared.rgb)).permute(2, 0, 1)[None]
        depth = torch.from_numpy(np.ascontiguousarray(prepared.depth))[None, None]
        h, w = prepared.depth.shape
        rgb = _pad_to(rgb.to(self.device), SIZE_DIVISOR)
        depth = _pad_to(depth.to(self.device), SIZE_DIVISOR)
        if self.channels_last:
            rgb = rgb.contiguous(memory_format=torch.channels_last)
            depth = depth.contiguous(memory_format=torch.channels_last)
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
