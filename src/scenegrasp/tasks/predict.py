"""The ``scenegrasp predict`` command: one image through :class:`~scenegrasp.inference.
predictor.Predictor`, its results as files (``conf/predict.yaml``).

Input: ``frame=<prefix>`` (a NOCS-layout frame: ``<prefix>_color.png``, ``<prefix>_depth.png``,
K from ``<prefix>_label.json`` or ``intrinsics``), or ``rgb=<png>`` + ``depth=<png|npy>`` +
``intrinsics=[fx, fy, cx, cy]`` (or a 3x3 K). A depth PNG is millimetres (uint16 or NOCS bgr8,
:func:`~scenegrasp.nocs.io.read_depth`); a ``.npy`` follows the predictor's unit rule (uint16
mm, float m), read without unpickling (:func:`~scenegrasp.utils.safe_npz.read_npy`).
``depth_scale=<metres per stored unit>`` states the unit instead (``0.001`` for millimetres,
``0.00025`` for a sensor storing quarter millimetres, ``1`` for metres): the file's numbers are
multiplied by it, and the result must still look like metres. An
unreadable colour or depth file is a one-line :class:`~scenegrasp.inference.predictor.
InputError` naming it and the expected format.

Output, in ``out_dir`` (default the run folder): ``predictions.json`` (readable: per object
class, score, R, t, scale, size, points, top grasps), ``predictions.npz`` (one-frame
:class:`~scenegrasp.predictions.PredictionSet`, for ``scenegrasp eval``),
``overlay.png`` and ``scene.glb`` (:mod:`scenegrasp.inference.overlay`).

With ``root=<NOCS-layout root> split=<split>`` every frame of the split is predicted instead,
into one ``predictions.npz`` (and a ``predictions.json`` summary with frames per second): what
``scenegrasp eval predictions=<it> root=<root> split=<split>`` scores.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import dataclass_from_config
from scenegrasp.inference.depth_refine import DepthRefineConfig
from scenegrasp.inference.grasp_filter import GraspFilterConfig
from scenegrasp.inference.overlay import build_scene, draw_overlay, write_glb, write_png
from scenegrasp.inference.predictor import (
    InferenceObject,
    InputError,
    Predictor,
    check_intrinsics,
    prepare_depth,
    to_frame_prediction,
)
from scenegrasp.nocs.io import NocsFormatError, read_depth, read_frame
from scenegrasp.predictions import PredictionSet
from scenegrasp.utils.io import write_json_atomic
from scenegrasp.utils.safe_npz import read_npy

__all__ = ["intrinsics_matrix", "load_inputs", "object_summary", "run_predict"]

log = logging.getLogger("scenegrasp")


def intrinsics_matrix(value: Any) -> np.ndarray:
    """``[fx, fy, cx, cy]`` or a 3x3 nested list -> (3, 3) K (checked)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (4,):
        fx, fy, cx, cy = arr
        arr = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    elif arr.shape != (3, 3):
        raise InputError(f"intrinsics must be [fx, fy, cx, cy] or a 3x3 K, got shape {arr.shape}")
    return check_intrinsics(arr)


def _need_file(path: Any, what: str) -> Path:
    p = Path(str(path))
    if not p.is_file():
        raise InputError(f"{what} not found: {p}")
    return p


RGB_EXPECTED = "expected a colour image file (PNG or JPEG, 8-bit, H x W x 3) that OpenCV reads"
DEPTH_EXPECTED = (
    "expected an (H, W) depth map: a .npy of uint16 millimetres or float metres (np.save), or a "
    "16-bit PNG of millimetres"
)


def _read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file (grey images are expanded to 3 channels)."""
    data = np.fromfile(str(path), dtype=np.uint8)
    if data.size == 0:
        raise InputError(f"rgb {path} is empty (0 bytes); {RGB_EXPECTED}")
    try:
        img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    except cv2.error:
        img = None
    if img is None:
        raise InputError(
            f"rgb {path} is not a readable image (corrupt, truncated or not an image file); "
            f"{RGB_EXPECTED}"
        )
    return np.ascontiguousarray(img[..., ::-1])


def _read_scaled_depth(path: Path, depth_scale: float) -> np.ndarray:
    """(H, W) float32 metres: the numbers of a single-channel depth ``.npy`` or PNG times
    ``depth_scale`` (metres per stored unit), checked as float metres."""
    if not (isinstance(depth_scale, int | float) and not isinstance(depth_scale, bool)
            and 0 < depth_scale < float("inf")):  # fmt: skip
        raise InputError(f"depth_scale must be a number > 0 (metres per unit), got {depth_scale!r}")
    raw: np.ndarray | None
    if path.suffix.lower() == ".npy":
        raw = read_npy(path, expected=DEPTH_EXPECTED, error=lambda m: InputError(f"depth {m}"))
    else:
        raw = cv2.imdecode(np.fromfile(str(path), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise InputError(f"depth {path} is not a readable image; {DEPTH_EXPECTED}")
    raw = np.asarray(raw)
    if raw.ndim != 2 or not (np.issubdtype(raw.dtype, np.integer)
                             or np.issubdtype(raw.dtype, np.floating)):  # fmt: skip
        raise InputError(
            f"depth {path}: with depth_scale, expected one channel of numbers, got shape "
            f"{raw.shape} {raw.dtype}"
        )
    try:
        return prepare_depth((raw.astype(np.float64) * float(depth_scale)).astype(np.float32))
    except InputError as exc:
        raise InputError(f"depth {path} x depth_scale {depth_scale:g}: {exc}") from None


def _read_depth_file(path: Path, depth_scale: float | None = None) -> np.ndarray:
    """(H, W) float32 metres of a depth ``.npy`` (uint16 mm / float m) or PNG (mm), or of
    either times ``depth_scale`` when it is given."""
    if depth_scale is not None:
        return _read_scaled_depth(path, depth_scale)
    if path.suffix.lower() == ".npy":
        arr = read_npy(path, expected=DEPTH_EXPECTED, error=lambda m: InputError(f"depth {m}"))
        if arr.size == 0:
            raise InputError(f"depth {path} is empty (shape {arr.shape}); {DEPTH_EXPECTED}")
        try:
            return prepare_depth(arr)
        except InputError as exc:
            raise InputError(f"depth {path}: {exc}; {DEPTH_EXPECTED}") from None
    try:
        return read_depth(path)
    except NocsFormatError as exc:
        raise InputError(f"depth {exc}; {DEPTH_EXPECTED}") from None


def load_inputs(cfg: DictConfig) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """(frame_id, (H, W, 3) uint8 RGB, (H, W) float32 depth m, (3, 3) K) from the config."""
    K_cfg = cfg.get("intrinsics")
    K_given = None if K_cfg is None else intrinsics_matrix(OmegaConf.to_object(K_cfg))
    if cfg.get("frame"):
        if cfg.get("depth_scale") is not None:
            raise InputError("depth_scale applies to depth=<file>; a frame= prefix is NOCS mm")
        prefix = Path(str(cfg.frame))
        for suffix in ("color.png", "depth.png"):
            _need_file(f"{prefix}_{suffix}", f"frame file {suffix}")
        frame = read_frame(prefix, intrinsics=K_given, allow_empty=True)
        frame_id = str(cfg.get("frame_id") or frame.frame_id)
        K = K_given if K_given is not None else frame.intrinsics
        return frame_id, frame.color, frame.depth, check_intrinsics(K)
    if not cfg.get("rgb") or not cfg.get("depth"):
        raise InputError("give frame=<NOCS frame prefix>, or rgb=<png> and depth=<png|npy>")
    rgb_path = _need_file(cfg.rgb, "rgb image")
    depth_path = _need_file(cfg.depth, "depth image")
    if K_given is None:
        raise InputError("intrinsics=[fx, fy, cx, cy] is needed with rgb= and depth=")
    return str(cfg.get("frame_id") or rgb_path.stem), _read_rgb(rgb_path), \
        _read_depth_file(depth_path, cfg.get("depth_scale")), K_given  # fmt: skip


def _floats(x: np.ndarray) -> list[Any]:
    return np.round(np.asarray(x, dtype=np.float64), 6).tolist()


def object_summary(obj: InferenceObject, top_grasps: int) -> dict[str, Any]:
    """A JSON-ready description of one object."""
    g = min(int(top_grasps), len(obj.grasp_poses))
    return {
        "class_id": obj.class_id,
        "category": obj.category,
        "score": round(obj.score, 6),
        "rotation": _floats(obj.rotation),
        "translation": _floats(obj.translation),
        "scale": round(obj.scale, 6),
        "size": _floats(obj.size),
        "size_m": _floats(obj.metric_size),
        "peak_uv": _floats(obj.peak_uv),
        "n_points": len(obj.points),
        "n_grasps": len(obj.grasp_poses),
        "top_grasps": [
            {
                "pose": _floats(obj.grasp_poses[k]),
                "width": round(float(obj.grasp_widths[k]), 6),
                "score": round(float(obj.grasp_scores[k]), 6),
            }
            for k in range(g)
        ],
    }


def _predictor(cfg: DictConfig) -> Predictor:
    overrides = {k: cfg[k] for k in ("heatmap_threshold", "min_distance", "centre_nms")
                 if cfg.get(k) is not None}  # fmt: skip
    settings = {"resample": bool(cfg.get("resample", True)),
                "max_peaks": int(cfg.get("max_peaks", 50)),
                "gs_threshold": float(cfg.get("gs_threshold", 0.5)),
                "refine": dataclass_from_config(DepthRefineConfig, cfg.get("refine"), "refine"),
                "grasp_filter": dataclass_from_config(GraspFilterConfig, cfg.get("grasp_filter"),
                                                      "grasp_filter"),
                **overrides}  # fmt: skip
    if cfg.get("onnx_dir"):
        if cfg.get("scene_checkpoint"):
            raise InputError("give scene_checkpoint or onnx_dir, not both")
        return Predictor.from_onnx(
            str(cfg.onnx_dir),
            runtime=str(cfg.get("runtime") or "onnxruntime"),
            precision=str(cfg.get("precision") or "fp32"),
            **settings,
        )
    if not cfg.get("scene_checkpoint"):
        raise InputError("scene_checkpoint=<stage-2 .ckpt> (or onnx_dir=<export>) is required")
    scene = _need_file(cfg.scene_checkpoint, "scene_checkpoint")
    shape = cfg.get("shape_checkpoint")
    if shape:
        _need_file(shape, "shape_checkpoint")
    return Predictor.from_checkpoint(scene, shape or None, str(cfg.get("device") or "cpu"),
                                     **settings)  # fmt: skip


def _source(cfg: DictConfig) -> str:
    return str(cfg.get("scene_checkpoint") or cfg.get("onnx_dir"))


def predict_split(cfg: DictConfig, predictor: Predictor) -> dict[str, Any]:
    """Every frame of ``cfg.root`` / ``cfg.split`` -> one ``predictions.npz`` for ``scenegrasp
    eval`` (frames are read one at a time; the sensor depth, as a camera would give it)."""
    from scenegrasp.nocs.root import NocsRoot

    if cfg.get("depth_scale") is not None:
        raise InputError("depth_scale applies to depth=<file>; a root= split is NOCS mm")
    root = NocsRoot(str(cfg.root), str(cfg.split), flavour=str(cfg.get("flavour") or "auto"),
                    recover_poses=False, max_frames=cfg.get("max_frames"))  # fmt: skip
    out_dir = Path(str(cfg.get("out_dir") or cfg.paths.output_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    frames, n_objects, t0 = [], 0, time.perf_counter()
    for i in range(len(root)):
        frame = root[i]
        objects = predictor.predict(frame.color, frame.depth, frame.intrinsics)
        frames.append(to_frame_prediction(frame.frame_id, objects))
        n_objects += len(objects)
        if (i + 1) % 20 == 0:
            log.info(
                "predicted %d / %d frames (%.1f s)", i + 1, len(root), time.perf_counter() - t0
            )
    path = PredictionSet.from_frames(
        frames, method="scenegrasp", scene_checkpoint=_source(cfg),
        root=str(cfg.root), split=str(cfg.split), **predictor.post_processing,
    ).save(out_dir / "predictions.npz")  # fmt: skip
    seconds = time.perf_counter() - t0
    summary = {"root": str(cfg.root), "split": str(cfg.split), "frames": len(root),
               "num_objects": n_objects, "seconds": seconds,
               "frames_per_s": len(root) / seconds if seconds > 0 else None,
               "scene_checkpoint": _source(cfg), **predictor.post_processing,
               "files": [path.name]}  # fmt: skip
    write_json_atomic(out_dir / "predictions.json", summary)
    log.info("%d frames, %d objects -> %s (score it: scenegrasp eval predictions=%s root=%s "
             "split=%s)", len(root), n_objects, path, path, cfg.root, cfg.split)  # fmt: skip
    return summary


def run_predict(cfg: DictConfig) -> dict[str, Any]:
    """The ``predict`` task (module docstring); returns the summary written to the JSON."""
    if cfg.get("root"):
        return predict_split(cfg, _predictor(cfg))
    frame_id, rgb, depth, K = load_inputs(cfg)
    predictor = _predictor(cfg)
    objects = predictor.predict(rgb, depth, K)
    out_dir = Path(str(cfg.get("out_dir") or cfg.paths.output_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    top = int(cfg.get("top_grasps", 5))
    frame = to_frame_prediction(frame_id, objects)
    PredictionSet.from_frames([frame], method="scenegrasp", scene_checkpoint=_source(cfg),
                              **predictor.post_processing).save(
        out_dir / "predictions.npz"
    )  # fmt: skip
    write_png(out_dir / "overlay.png", draw_overlay(rgb, K, objects, top_grasps=top))
    files = ["predictions.json", "predictions.npz", "overlay.png"]
    if cfg.get("glb", True):
        scene = build_scene(rgb, depth, K, objects, top_grasps=top,
                            max_points=int(cfg.get("glb_max_points", 20000)))  # fmt: skip
        write_glb(out_dir / "scene.glb", scene)
        files.append("scene.glb")
    summary = {
        "frame_id": frame_id,
        "image_size": [int(rgb.shape[0]), int(rgb.shape[1])],
        "intrinsics": _floats(K),
        "resampled_to_training_camera": predictor.train_camera is not None and predictor.resample,
        **predictor.post_processing,
        "scene_checkpoint": _source(cfg),
        "num_objects": len(objects),
        "objects": [object_summary(o, top) for o in objects],
        "files": files,
    }
    write_json_atomic(out_dir / "predictions.json", summary)
    log.info("%d objects in %s; files in %s", len(objects), frame_id, out_dir)
    return summary
