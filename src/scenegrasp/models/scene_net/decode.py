"""From the scene network's maps to objects with shapes and grasps: peaks, cells, poses, then one
stage-1 decode for every object (protocol: docs/stage2.md#decoding)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import torch
from torch import Tensor

from scenegrasp.encoding.peaks import (
    Detections,
    centre_suppression,
    detection_classes,
    find_peaks,
    window_class,
)
from scenegrasp.encoding.pose_anchor import (
    PoseAnchor,
)
from scenegrasp.encoding.pose_channels import CELL_STRIDE
from scenegrasp.encoding.pose_decode import nocs_refined, pose_from_channels
from scenegrasp.encoding.rotation import rotation_channels
from scenegrasp.geometry.grasp_torch import grasp_pose
from scenegrasp.gripper import PandaGripper
from scenegrasp.models.shape_grasp_ae import ShapeGraspOutput

__all__ = [
    "Detections",
    "ObjectPrediction",
    "ShapeDecoder",
    "centre_suppression",
    "decode_batch",
    "decode_scene",
    "detection_classes",
    "find_peaks",
    "pose_from_channels",
    "read_objects",
    "to_camera",
    "window_class",
]


class ShapeDecoder(Protocol):
    """What :func:`decode_scene` needs of the stage-1 model: the torch
    :class:`~scenegrasp.models.shape_grasp_ae.ShapeGraspAE` or its onnxruntime session."""

    def decode(
        self, embedding: Tensor, scale: Tensor, category: Tensor | None = None
    ) -> ShapeGraspOutput:
        """(K, E) embeddings, (K,) metric scales, (K,) NOCS class ids (for a decoder with a
        category x scale grasp prior; ignored otherwise) -> K decoded objects."""
        ...


@dataclass
class ObjectPrediction:
    """One object in the camera frame (REFERENCE section 1); tensors on the decoder's device.

    Attributes:
        class_id, score, scale: 0-d tensors (int64 NOCS id, heatmap value, metres).
        rotation: (3, 3); translation: (3,) metres: ``p_cam = t + R (scale p_canonical)``.
        embedding: (E,); peak: (2,) int64 pixel (v, u).
        points: (N, 3) decoded surface points, camera frame (m).
        points_canonical: (N, 3) the same in the canonical frame (unit bbox diagonal).
        size: (3,) metres: extents of the decoded points along the object's axes (3D box size).
        point_grasp_success: (N,) gs of every point (dense, unfiltered).
        grasp_poses: (G, 4, 4) grasp poses (eq. 1), camera frame, ``gs > gs_threshold``, sorted
            by gs descending.
        grasp_success: (G,) their gs; grasp_width: (G,) metres; grasp_contacts: (G, 3) contact
            points ``p`` in the camera frame; grasp_index: (G,) int64 their rows in ``points``.
    """

    class_id: Tensor
    score: Tensor
    scale: Tensor
    rotation: Tensor
    translation: Tensor
    embedding: Tensor
    peak: Tensor
    points: Tensor
    points_canonical: Tensor
    size: Tensor
    point_grasp_success: Tensor
    grasp_poses: Tensor
    grasp_success: Tensor
    grasp_width: Tensor
    grasp_contacts: Tensor
    grasp_index: Tensor

    @property
    def pose(self) -> Tensor:
        """(4, 4) object pose [R | t] canonical (times scale) -> camera."""
        pose = torch.eye(4, dtype=self.rotation.dtype, device=self.rotation.device)
        pose[:3, :3] = self.rotation
        pose[:3, 3] = self.translation
        return pose


def read_objects(
    outputs: Mapping[str, Tensor],
    image_index: int,
    peaks: Tensor,
    representation: str = "9d",
    stride: int = CELL_STRIDE,
    class_window: int = 2,
    onnx_safe: bool = False,
    anchor: PoseAnchor | None = None,
    centre_nms: float = 0.0,
) -> Detections:
    """Read the objects at ``peaks`` (K, 2) (v, u) of image ``image_index`` of the batch.

    Args:
        outputs: the network's maps (see the module docstring); only ``heatmap``,
            ``segmentation``, ``embedding`` and ``pose`` are read.
        representation: the pose map's rotation channels, ``"9d"`` or ``"6d"``.
        stride: pixels per cell of the embedding and pose maps.
        class_window: half size r of the (2r+1)^2 window whose mean logits give the class.
        onnx_safe: rotations without SVD (see :mod:`scenegrasp.encoding.rotation`).
        anchor: the batch's input depth and intrinsics, for a network whose pose channels are
            ``"anchored"`` (:mod:`~scenegrasp.encoding.pose_anchor`); ``None``: they
            are absolute.
        centre_nms: drop a detection whose centre lies within ``centre_nms`` x the larger of
            the two scales of a higher-scoring detection of the same class
            (:func:`centre_suppression`); 0: off.

    Returns:
        The detections, in the order of ``peaks``, without those dropped (class 0, scale <= 0,
        non-finite values).
    """
    _check_outputs(outputs, representation, stride)
    if peaks.ndim != 2 or peaks.shape[1] != 2:
        raise ValueError(f"peaks must have shape (K, 2) (v, u), got {tuple(peaks.shape)}")
    if class_window < 0:
        raise ValueError(f"class_window must be >= 0, got {class_window}")
    heatmap = outputs["heatmap"][image_index, 0]
    embedding_map = outputs["embedding"][image_index]
    pose_map = outputs["pose"][image_index]
    peaks = peaks.to(device=heatmap.device, dtype=torch.long)
    v, u = peaks[:, 0], peaks[:, 1]
    class_id = detection_classes(outputs, image_index, v, u, class_window, stride)
    cell_v = (v // stride).clamp(0, pose_map.shape[1] - 1)
    cell_u = (u // stride).clamp(0, pose_map.shape[2] - 1)
    embedding = embedding_map[:, cell_v, cell_u].T
    pose = pose_map[:, cell_v, cell_u].T
    yaw = outputs["yaw"][image_index][:, cell_v, cell_u].T if "yaw" in outputs else None
    finite = torch.isfinite(embedding).all(dim=1) & torch.isfinite(pose).all(dim=1)
    if yaw is not None:
        finite &= torch.isfinite(yaw).all(dim=1)
    # The SVD raises on non-finite input: zero those rows (they are dropped below) first.
    pose = torch.where(finite[:, None], pose, torch.zeros_like(pose))
    batch = torch.full_like(cell_v, image_index)
    rotation, translation, scale = pose_from_channels(
        pose, batch, cell_v, cell_u, representation, anchor, stride, onnx_safe, class_id, yaw
    )
    finite &= torch.isfinite(translation).all(dim=1) & torch.isfinite(scale)
    if anchor is not None and anchor.nocs_pose is not None and len(pose) > 0:
        rotation, translation, scale = nocs_refined(
            outputs, image_index, anchor, class_id, peaks, rotation, translation, scale
        )
    detections = Detections(
        class_id=class_id,
        score=heatmap[v, u],
        embedding=embedding,
        rotation=rotation,
        translation=translation,
        scale=scale,
        peaks=peaks,
    )
    detections = detections.select((class_id != 0) & (scale > 0) & finite)
    if centre_nms > 0 and len(detections) > 1:
        detections = detections.select(centre_suppression(detections, centre_nms))
    return detections


def decode_batch(
    outputs: Mapping[str, Tensor],
    representation: str = "9d",
    threshold: float = 0.5,
    min_distance: int = 10,
    max_peaks: int = 50,
    stride: int = CELL_STRIDE,
    class_window: int = 2,
    onnx_safe: bool = False,
    anchor: PoseAnchor | None = None,
    centre_nms: float = 0.0,
) -> list[Detections]:
    """The detections of every image of the batch: :func:`find_peaks` + :func:`read_objects`
    (``anchor``, ``centre_nms``: see there)."""
    _check_outputs(outputs, representation, stride)
    heatmaps = outputs["heatmap"]
    return [
        read_objects(
            outputs,
            b,
            find_peaks(heatmaps[b, 0], threshold, min_distance, max_peaks),
            representation,
            stride,
            class_window,
            onnx_safe,
            anchor,
            centre_nms,
        )
        for b in range(heatmaps.shape[0])
    ]


def to_camera(
    detections: Detections,
    decoded: ShapeGraspOutput,
    gs_threshold: float = 0.5,
    d0: float = PandaGripper.d0,
) -> list[ObjectPrediction]:
    """The K detected objects with their decoded shapes and grasps, in the camera frame.

    Args:
        detections: K detections (of one image, or :meth:`Detections.cat` of several).
        decoded: the stage-1 decoder's output for their ``(embedding, scale)``, decoded in ONE
            batch, row k for detection k (``points`` (K, N, 3), ``approach``/``baseline``
            (K, N, 3), ``grasp_prob`` and ``width`` (K, N)).
        gs_threshold: keep grasps with success strictly above this.
        d0: gripper base -> finger-pad centre (m), eq. 1.

    Returns:
        K :class:`ObjectPrediction`, in the order of ``detections``. All maths is batched over
        the K objects; the loop only splits the results.
    """
    k = len(detections)
    if len(decoded) != k:
        raise ValueError(f"decoded holds {len(decoded)} objects for {k} detections")
    canonical = decoded.points
    rotation = detections.rotation.to(canonical)
    translation = detections.translation.to(canonical)
    scale = detections.scale.to(canonical)
    metric = scale[:, None, None] * canonical
    points = _rotate(rotation, metric) + translation[:, None, :]
    approach = _rotate(rotation, decoded.approach)
    baseline = _rotate(rotation, decoded.baseline)
    width = decoded.width
    success = decoded.grasp_prob
    keep = success > gs_threshold
    ranked = torch.where(keep, success, torch.full_like(success, float("-inf")))
    order = torch.sort(ranked, dim=1, descending=True, stable=True).indices
    counts_tensor = keep.sum(dim=1)
    counts = counts_tensor.tolist()
    # poses of the kept grasps only (all K objects in one call), object by object, best first
    rows = torch.arange(k, device=order.device).repeat_interleave(counts_tensor)
    cols = order[
        torch.arange(order.shape[1], device=order.device)[None, :] < counts_tensor[:, None]
    ]
    kept_poses = grasp_pose(points[rows, cols], approach[rows, cols], baseline[rows, cols],
                            width[rows, cols], d0).split(counts)  # fmt: skip
    size = scale[:, None] * (canonical.amax(dim=1) - canonical.amin(dim=1))
    objects = []
    for i in range(k):
        idx = order[i, : counts[i]]
        objects.append(
            ObjectPrediction(
                class_id=detections.class_id[i],
                score=detections.score[i],
                scale=detections.scale[i],
                rotation=detections.rotation[i],
                translation=detections.translation[i],
                embedding=detections.embedding[i],
                peak=detections.peaks[i],
                points=points[i],
                points_canonical=canonical[i],
                size=size[i],
                point_grasp_success=success[i],
                grasp_poses=kept_poses[i],
                grasp_success=success[i, idx],
                grasp_width=width[i, idx],
                grasp_contacts=points[i, idx],
                grasp_index=idx,
            )
        )
    return objects


def _rotate(rotation: Tensor, vectors: Tensor) -> Tensor:
    """(K, 3, 3) rotations applied to (K, N, 3) vectors."""
    return torch.einsum("kij,knj->kni", rotation, vectors)


def decode_scene(
    outputs: Mapping[str, Tensor],
    autoencoder: ShapeDecoder,
    representation: str = "9d",
    threshold: float = 0.5,
    min_distance: int = 10,
    max_peaks: int = 50,
    gs_threshold: float = 0.5,
    stride: int = CELL_STRIDE,
    class_window: int = 2,
    onnx_safe: bool = False,
    lap: Callable[[str], None] | None = None,
    anchor: PoseAnchor | None = None,
    centre_nms: float = 0.0,
) -> list[list[ObjectPrediction]]:
    """Network maps -> the objects of every image, with ONE decoder pass for all of them.

    The detections of all B images are concatenated, decoded by ``autoencoder.decode`` (any
    object with that method: the torch AE or its ONNX session) in one batch (under
    ``torch.no_grad`` only if the caller uses it), and split back per image. ``lap(stage)``,
    when given, is called after each stage ("peaks", "decode", "transforms"): a stage timer.
    ``anchor``, ``centre_nms``: see :func:`read_objects`.
    """
    per_image = decode_batch(
        outputs, representation, threshold, min_distance, max_peaks, stride, class_window,
        onnx_safe, anchor, centre_nms,
    )  # fmt: skip
    everything = Detections.cat(per_image)
    if lap is not None:
        lap("peaks")
    if len(everything) == 0:
        return [[] for _ in per_image]
    decoded = autoencoder.decode(
        everything.embedding, everything.scale, category=everything.class_id
    )
    if lap is not None:
        lap("decode")
    objects = to_camera(everything, decoded, gs_threshold)
    if lap is not None:
        lap("transforms")
    result, start = [], 0
    for dets in per_image:
        result.append(objects[start : start + len(dets)])
        start += len(dets)
    return result


def _check_outputs(outputs: Mapping[str, Tensor], representation: str, stride: int) -> None:
    """Raise ``ValueError`` unless the four maps are there with consistent shapes."""
    missing = [k for k in ("heatmap", "segmentation", "embedding", "pose") if k not in outputs]
    if missing:
        raise ValueError(f"network outputs lack {missing}; got keys {sorted(outputs)}")
    heat, seg, emb, pose = (outputs[k] for k in ("heatmap", "segmentation", "embedding", "pose"))
    if heat.ndim != 4 or heat.shape[1] != 1:
        raise ValueError(f"heatmap must have shape (B, 1, H, W), got {tuple(heat.shape)}")
    b, _, height, width = heat.shape
    if seg.ndim != 4 or seg.shape[0] != b or seg.shape[2:] != heat.shape[2:]:
        raise ValueError(
            f"segmentation must have shape (B, C, H, W) = ({b}, C, {height}, {width}), "
            f"got {tuple(seg.shape)}"
        )
    cells = [(height + stride - 1) // stride, height // stride]
    cols = [(width + stride - 1) // stride, width // stride]
    channels = rotation_channels(representation) + 4
    for name, x, c in (("embedding", emb, None), ("pose", pose, channels)):
        ok = x.ndim == 4 and x.shape[0] == b and x.shape[2] in cells and x.shape[3] in cols
        if not ok or (c is not None and x.shape[1] != c):
            raise ValueError(
                f"{name} must have shape (B, {c or 'E'}, H/{stride}, W/{stride}) = "
                f"({b}, {c or 'E'}, {height // stride}, {width // stride}) for a {height} x "
                f"{width} heatmap and rotation {representation!r}, got {tuple(x.shape)}"
            )
    cell_class = outputs.get("cell_class")
    if cell_class is not None:
        expected = (b, seg.shape[1], *pose.shape[2:])
        if tuple(cell_class.shape) != expected:
            raise ValueError(
                f"cell_class must have shape {expected} (the segmentation's classes at the pose "
                f"map's cells), got {tuple(cell_class.shape)}"
            )
    yaw = outputs.get("yaw")
    if yaw is not None and (yaw.ndim != 4 or yaw.shape[0] != b or yaw.shape[1] % 2
                            or yaw.shape[1] < 2 or yaw.shape[2:] != pose.shape[2:]):  # fmt: skip
        raise ValueError(
            f"yaw must have shape (B, 2K, h, w) = ({b}, 2K, {pose.shape[2]}, {pose.shape[3]}) "
            f"(K bin logits and K residuals at the pose map's cells), got {tuple(yaw.shape)}"
        )
    if emb.shape[2:] != pose.shape[2:]:
        raise ValueError(f"embedding {tuple(emb.shape)} and pose {tuple(pose.shape)} cells differ")
