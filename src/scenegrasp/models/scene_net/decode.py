"""From the scene network's maps to objects with shapes and grasps (REFERENCE section 5, inference).

The network (:class:`~scenegrasp.models.scene_net.network.SceneGraspNet`) returns a mapping of
``heatmap`` (B, 1, H, W) in [0, 1], ``segmentation`` logits (B, 7, H, W), ``embedding``
(B, E, H/8, W/8) and ``pose`` (B, R + 4, H/8, W/8) = [rotation raw (R = 9 "9d" / 6 "6d") |
translation (3, m, camera frame) | scale (1, m, bbox diagonal)], with the pose convention
``p_cam = t + R @ (scale * p_canonical)``. Decoding, all in torch (any device)::

    dets = decode_batch(out, "9d")        # list of Detections, one per image
    objs = decode_scene(out, ae, "9d")    # the whole pipeline: list[list[ObjectPrediction]]
    dets = decode_batch(out, "9d", anchor=anchor_for("anchored", depth, K))  # anchored pose maps

1. :func:`find_peaks`: local maxima of the heatmap (min distance 10 px, threshold 0.5).
2. :func:`read_objects`: embedding and pose at the peak's stride-8 cell, the class from the
   segmentation, the rotation projected onto SO(3)
   (:func:`~scenegrasp.models.scene_net.rotation.rotation_from_output`).
3. One :meth:`~scenegrasp.models.shape_grasp_ae.ShapeGraspAE.decode` for all K objects, then
   :func:`to_camera`: points and grasp poses in the camera frame, grasps with gs > 0.5 sorted.

Decisions:

* **Peaks** (:func:`find_peaks`): a pixel is a candidate when it equals the max of its
  ``(2 d + 1)^2`` window (d = ``min_distance``) and is ``>= threshold``. Candidates within each
  other's window always have equal values (each is the max of a window holding the other), so a
  second max-pool over ``-raster_index`` keeps, of every such group, the first pixel in raster
  order (smallest v, then smallest u): the peaks are pairwise more than d apart (Chebyshev), a
  plateau gives one peak (its first pixel; a plateau wider than the window only where it is not
  raster-connected within d, e.g. a U), and equal peaks closer than d give one. NaN pixels are
  never peaks (and, the max-pool propagating NaN, suppress candidates within d). Peaks are
  sorted by value, descending, ties in raster order (a stable sort; ONNX ``TopK`` breaks ties
  the same way). No Python loop over pixels: two max-pools, a ``nonzero`` and a sort.
* **Cells.** A peak at pixel (u, v) reads cell ``(v // stride, u // stride)``, clamped to the
  field, exactly where :mod:`scenegrasp.data.scene_targets` puts an instance's peak-cell target.
* **Class** (:func:`detection_classes`): argmax of the segmentation logits averaged over the
  ``(2 r + 1)^2`` window around the peak (r = ``class_window``, 2 by default: 5 x 5 px), pixels
  outside the image left out. The peak is the object's mask-pixel mean, so a window votes more
  robustly than one pixel at a mask edge or a hole (a mug seen from the top, a bowl); averaging
  logits rather than probabilities is the brief's choice (the two agree unless the window is
  split). A network with a cell class head (``cell_class`` in the outputs) gives the class as
  the argmax of those logits at the peak's cell instead.
* **Dropped detections**: class 0 (background: the segmentation says there is no object; the
  targets give no distractor a heatmap by default), scale ``<= 0`` (no object has one, and the
  shape decoder refuses it: clamping to a small positive scale would invent a tiny object), and
  any non-finite value in the embedding or the pose vector. ``score`` is the heatmap value at the
  peak.
* **Pose channels.** An ``"anchored"`` network's pose channels are offsets from their cell, its
  observed depth and its viewing ray; :func:`pose_from_channels` decodes them with the
  network's input depth and intrinsics (``anchor``, a
  :class:`~scenegrasp.models.scene_net.pose_anchor.PoseAnchor`; build it with
  :func:`~scenegrasp.models.scene_net.pose_anchor.decode_anchor`). ``anchor=None``: the
  paper's absolute channels, read as they are (metres, raw embeddings, not the public code's
  x100). A network with a NOCS head gets its rotation (or its whole pose) from the fit of
  :mod:`~scenegrasp.models.scene_net.nocs_fit` where that fit succeeds. A network with yaw
  bins (``yaw`` in the outputs) gives the classes without a symmetry axis the yaw of the best
  bin at the peak's cell (:mod:`~scenegrasp.models.scene_net.yaw_bins`).
* **Grasps** (:func:`to_camera`): the decoder's contact point in metres is ``s p`` (canonical
  ``p``), in the camera frame ``c = t + R s p``; approach and baseline are directions, rotated by
  ``R`` only; the width is metric (the decoder conditions on the metric scale). The pose is
  paper eq. 1 (:func:`scenegrasp.geometry.grasp_torch.grasp_pose`): columns ``[b, a x b, a]``,
  origin ``c + w/2 b - d0 a``. Grasps with ``gs > gs_threshold`` are kept, sorted by ``gs``
  descending (ties by point index).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import torch
from torch import Tensor
from torch.nn import functional as F

from scenegrasp.geometry.grasp_torch import grasp_pose
from scenegrasp.gripper import PandaGripper
from scenegrasp.models.scene_net.heads import PoseParts, split_pose
from scenegrasp.models.scene_net.nocs_fit import fit_detections
from scenegrasp.models.scene_net.pose_anchor import (
    PoseAnchor,
    anchor_depth,
    decode_anchored,
    scale_reference,
)
from scenegrasp.models.scene_net.rotation import rotation_channels
from scenegrasp.models.scene_net.yaw_bins import apply_yaw_bins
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


CELL_STRIDE = 8
#: Raster indices above this are not exact in float32: the tie-break pool switches to float64.
_FLOAT32_EXACT = 2**24


@dataclass
class Detections:
    """K detected objects of one image (or several images, :meth:`cat`), as tensors.

    Attributes:
        class_id: (K,) int64 NOCS class id, 1..6.
        score: (K,) heatmap value at the peak.
        embedding: (K, E) shape-grasp embedding read at the peak's cell.
        rotation: (K, 3, 3) rotation (orthonormal, det +1), canonical -> camera.
        translation: (K, 3) metres, camera frame.
        scale: (K,) metres, bounding-box diagonal, > 0.
        peaks: (K, 2) int64 peak pixel (v, u) = (row, column).
    """

    class_id: Tensor
    score: Tensor
    embedding: Tensor
    rotation: Tensor
    translation: Tensor
    scale: Tensor
    peaks: Tensor

    def __len__(self) -> int:
        return int(self.class_id.shape[0])

    def select(self, index: Tensor) -> Detections:
        """The detections at ``index`` (a (K,) bool mask or int64 indices)."""
        return self._map(lambda t: t[index])

    def to(self, device: torch.device | str) -> Detections:
        """A copy with every tensor on ``device``."""
        return self._map(lambda t: t.to(device))

    @staticmethod
    def cat(detections: Sequence[Detections]) -> Detections:
        """Concatenate the detections of several images (at least one), in order."""
        if not detections:
            raise ValueError("Detections.cat needs at least one Detections")
        fields = [f.name for f in dataclasses.fields(Detections)]
        return Detections(
            **{name: torch.cat([getattr(d, name) for d in detections]) for name in fields}
        )

    def _map(self, fn: Callable[[Tensor], Tensor]) -> Detections:
        return Detections(
            **{f.name: fn(getattr(self, f.name)) for f in dataclasses.fields(Detections)}
        )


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


def find_peaks(
    heatmap: Tensor, threshold: float = 0.5, min_distance: int = 10, max_peaks: int = 50
) -> Tensor:
    """Local maxima of an (H, W) heatmap -> (K, 2) int64 pixels (v, u), K <= ``max_peaks``.

    See the module docstring for the rule (window max, ``>= threshold``, one peak per plateau:
    the first pixel in raster order; pairwise Chebyshev distance > ``min_distance``) and the
    order (value descending, ties in raster order).
    """
    if not isinstance(heatmap, Tensor) or heatmap.ndim != 2 or not heatmap.is_floating_point():
        got = tuple(heatmap.shape) if isinstance(heatmap, Tensor) else type(heatmap).__name__
        raise ValueError(f"heatmap must be a floating-point (H, W) tensor, got {got}")
    if int(min_distance) != min_distance or min_distance < 0:
        raise ValueError(f"min_distance must be a non-negative int, got {min_distance!r}")
    if int(max_peaks) != max_peaks or max_peaks < 0:
        raise ValueError(f"max_peaks must be a non-negative int, got {max_peaks!r}")
    d = int(min_distance)
    height, width = heatmap.shape
    h = heatmap[None, None]
    candidate = (h == _window_max(h, d)) & (h >= threshold)
    index_dtype = torch.float32 if height * width <= _FLOAT32_EXACT else torch.float64
    index = torch.arange(height * width, device=heatmap.device, dtype=index_dtype)
    key = torch.where(candidate, -index.reshape(h.shape), float("-inf"))
    first = candidate & (key == _window_max(key, d))
    flat = first.flatten().nonzero().squeeze(1)
    values = heatmap.flatten()[flat]
    order = torch.sort(values, descending=True, stable=True).indices[: int(max_peaks)]
    chosen = flat[order]
    return torch.stack((chosen // width, chosen % width), dim=1)


def _window_max(x: Tensor, d: int) -> Tensor:
    """(1, 1, H, W) -> max over the (2d+1)^2 window around each pixel (outside: -inf).

    The same as ``F.max_pool2d(x, 2 d + 1, stride=1, padding=d)`` (NaN propagates too), as two
    separable 1-D window maxima by doubling: ~log2(2 d + 1) elementwise maxima per axis instead
    of (2 d + 1)^2 comparisons per pixel (max_pool2d took ~120 ms at 640x480, d = 10, here).
    """
    return _axis_window_max(_axis_window_max(x, d, 3), d, 2)


def _axis_window_max(x: Tensor, d: int, dim: int) -> Tensor:
    """Max over ``[i - d, i + d]`` along ``dim`` of a 4-D tensor (outside: -inf)."""
    n, width = x.shape[dim], 2 * d + 1
    pad = [0, 0, 0, 0]
    pad[2 * (3 - dim)], pad[2 * (3 - dim) + 1] = d, d
    m = F.pad(x, pad, value=float("-inf")) if d else x
    span = 1  # m[i] = max over [i, i + span) of the padded row
    while 2 * span <= width:
        m = torch.maximum(
            m.narrow(dim, 0, m.shape[dim] - span), m.narrow(dim, span, m.shape[dim] - span)
        )
        span *= 2
    return torch.maximum(m.narrow(dim, 0, n), m.narrow(dim, width - span, n))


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
        onnx_safe: rotations without SVD (see :mod:`scenegrasp.models.scene_net.rotation`).
        anchor: the batch's input depth and intrinsics, for a network whose pose channels are
            ``"anchored"`` (:mod:`~scenegrasp.models.scene_net.pose_anchor`); ``None``: they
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
        rotation, translation, scale = _nocs_refined(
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


def centre_suppression(detections: Detections, factor: float) -> Tensor:
    """(K,) bool: the detections no higher-scoring detection of the same class overlaps.

    Two detections overlap when their centres are closer than ``factor`` x the larger of their
    scales. With anchored pose channels every cell of an object points at its centre, so two
    peaks on one object decode to nearly one 3D point. A detection is dropped if ANY
    higher-scoring one overlaps it, kept or not ("fast NMS", no loop over detections: it may
    drop a little more than greedy NMS would).
    """
    t, s, c = detections.translation, detections.scale, detections.class_id
    order = torch.argsort(-detections.score, stable=True)
    rank = torch.empty_like(order)
    rank[order] = torch.arange(len(order), device=order.device)
    close = torch.cdist(t, t) < factor * torch.maximum(s[:, None], s[None, :])
    higher = rank[None, :] < rank[:, None]  # [i, j]: j scores higher than i
    return ~(close & higher & (c[:, None] == c[None, :])).any(dim=1)


def _nocs_refined(
    outputs: Mapping[str, Tensor],
    image_index: int,
    anchor: PoseAnchor,
    class_id: Tensor,
    peaks: Tensor,
    rotation: Tensor,
    translation: Tensor,
    scale: Tensor,
) -> PoseParts:
    """The detections' pose with the NOCS-map fit where it succeeded (``anchor.nocs_pose``:
    the rotation only, or rotation, translation and scale)."""
    if "nocs" not in outputs:
        raise ValueError("decoding asks for the NOCS fit but the outputs have no 'nocs' map")
    fit = fit_detections(
        class_id, peaks, translation, scale.clamp_min(1e-3),
        outputs["segmentation"][image_index], outputs["nocs"][image_index],
        anchor.depth[image_index, 0].to(translation.dtype), anchor.intrinsics[image_index],
    )  # fmt: skip
    ok = fit.valid & torch.isfinite(fit.rotation).flatten(1).all(1)
    rotation = torch.where(ok[:, None, None], fit.rotation.to(rotation.dtype), rotation)
    if anchor.nocs_pose == "all":
        translation = torch.where(ok[:, None], fit.translation.to(translation.dtype), translation)
        scale = torch.where(ok, fit.scale.to(scale.dtype), scale)
    return PoseParts(rotation, translation, scale)


def pose_from_channels(
    pose: Tensor,
    batch: Tensor,
    cell_v: Tensor,
    cell_u: Tensor,
    representation: str = "9d",
    anchor: PoseAnchor | None = None,
    stride: int = CELL_STRIDE,
    onnx_safe: bool = False,
    class_id: Tensor | None = None,
    yaw: Tensor | None = None,
) -> PoseParts:
    """(N, R + 4) pose channels read at N cells (image ``batch``, row ``cell_v``, column
    ``cell_u``) -> camera-frame rotation (N, 3, 3), translation (N, 3) m, scale (N,) m.

    ``anchor``: the input depth and intrinsics of an ``"anchored"`` network; ``None``: the
    channels are absolute. ``class_id`` (N,): the objects' classes (for a scale prior and the
    yaw bins). ``yaw`` (N, 2K): the ``yaw`` channels at the same cells, if the network has them.
    """
    if anchor is None or not anchor.anchored:
        parts = split_pose(pose, representation, onnx_safe=onnx_safe)
    else:
        z_anchor = anchor_depth(anchor.depth, batch, cell_v, cell_u, stride)
        k = anchor.intrinsics.to(pose.dtype)[batch]
        parts = decode_anchored(pose, cell_v, cell_u, z_anchor, k, stride, representation,
                                onnx_safe, scale_reference(anchor, class_id))  # fmt: skip
    if yaw is None:
        return parts
    if class_id is None:
        raise ValueError("decoding yaw bins needs the objects' class ids")
    rotation = apply_yaw_bins(parts.rotation, parts.translation, yaw, class_id)
    return PoseParts(rotation, parts.translation, parts.scale)


def window_class(segmentation: Tensor, v: Tensor, u: Tensor, radius: int) -> Tensor:
    """(C, H, W) logits, (K,) rows and columns -> (K,) int64 argmax of the window-mean logits.

    The window is ``[v - radius, v + radius] x [u - radius, u + radius]``, cut at the image
    border (outside pixels do not count).
    """
    _, height, width = segmentation.shape
    offsets = torch.arange(-radius, radius + 1, device=v.device)
    rows = (v[:, None] + offsets[None, :])[:, :, None]  # (K, w, 1)
    cols = (u[:, None] + offsets[None, :])[:, None, :]  # (K, 1, w)
    inside = ((rows >= 0) & (rows < height)) & ((cols >= 0) & (cols < width))  # (K, w, w)
    logits = segmentation[:, rows.clamp(0, height - 1), cols.clamp(0, width - 1)]  # (C, K, w, w)
    weight = inside.to(logits.dtype)
    mean = (logits * weight).sum(dim=(-2, -1)) / weight.sum(dim=(-2, -1))
    return mean.argmax(dim=0)


def detection_classes(outputs: Mapping[str, Tensor], image_index: int, v: Tensor, u: Tensor,
                      class_window: int = 2, stride: int = CELL_STRIDE) -> Tensor:  # fmt: skip
    """(K,) int64 class ids of the objects at pixels (``v``, ``u``) (K,) of image ``image_index``:
    the argmax of the ``cell_class`` logits at their cells when the network has that head, else
    :func:`window_class` of the segmentation (radius ``class_window``)."""
    if "cell_class" not in outputs:
        return window_class(outputs["segmentation"][image_index], v, u, class_window)
    logits = outputs["cell_class"][image_index]
    cell_v = (v // stride).clamp(0, logits.shape[1] - 1)
    cell_u = (u // stride).clamp(0, logits.shape[2] - 1)
    return logits[:, cell_v, cell_u].argmax(dim=0)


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
    poses = grasp_pose(points, approach, baseline, width, d0)  # (K, N, 4, 4)
    success = decoded.grasp_prob
    keep = success > gs_threshold
    ranked = torch.where(keep, success, torch.full_like(success, float("-inf")))
    order = torch.sort(ranked, dim=1, descending=True, stable=True).indices
    counts = keep.sum(dim=1).tolist()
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
                grasp_poses=poses[i, idx],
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
