"""Objects found in the heatmap: peaks, their classes, their cells, and centre suppression."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional as F

from scenegrasp.encoding.pose_channels import CELL_STRIDE

__all__ = ["Detections", "centre_suppression", "detection_classes", "find_peaks", "window_class"]

#: Raster indices above this are not exact in float32: the tie-break pool switches to float64.
_FLOAT32_EXACT = 2**24
#: Up to this many candidates the plateau tie-break compares them pairwise (else a window pass).
_PAIRWISE_CANDIDATES = 1024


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
    empty = torch.zeros(0, 2, dtype=torch.long, device=heatmap.device)
    above = heatmap >= threshold
    if max_peaks == 0 or not bool(above.any()):
        return empty
    # Only pixels >= threshold can be peaks, and only values >= threshold (or NaN) can beat
    # them: the window maxima are taken over the box around those pixels, the rest at -inf.
    rows, cols = above.any(dim=1).nonzero().squeeze(1), above.any(dim=0).nonzero().squeeze(1)
    v0, v1 = max(int(rows[0]) - d, 0), min(int(rows[-1]) + d + 1, height)
    u0, u1 = max(int(cols[0]) - d, 0), min(int(cols[-1]) + d + 1, width)
    box = heatmap[v0:v1, u0:u1]
    h = torch.where(box < threshold, float("-inf"), box)[None, None]  # NaN stays NaN
    candidate = (h == _window_max(h, d)) & (h >= threshold)
    vu = candidate[0, 0].nonzero()  # raster order
    if len(vu) <= _PAIRWISE_CANDIDATES:
        # one peak per plateau: a candidate with an earlier candidate in its window is not one
        cheb = (vu[:, None, :] - vu[None, :, :]).abs().amax(dim=-1)
        earlier = torch.ones(len(vu), len(vu), dtype=torch.bool, device=vu.device).tril(-1)
        vu = vu[~((cheb <= d) & earlier).any(dim=1)]
    else:
        bw = u1 - u0
        index_dtype = torch.float32 if (v1 - v0) * bw <= _FLOAT32_EXACT else torch.float64
        index = torch.arange(h.numel(), device=heatmap.device, dtype=index_dtype)
        key = torch.where(candidate, -index.reshape(h.shape), float("-inf"))
        vu = (candidate & (key == _window_max(key, d)))[0, 0].nonzero()
    values = box[vu[:, 0], vu[:, 1]]
    order = torch.sort(values, descending=True, stable=True).indices[: int(max_peaks)]
    return vu[order] + torch.tensor([v0, u0], device=vu.device)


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
