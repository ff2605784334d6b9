"""Image-anchored pose channels: the pose field read relative to its cell, its depth and its ray.

The paper's pose field holds the absolute camera-frame translation (x, y, z) and the scale in
metres at every stride-8 cell. A fully convolutional feature cannot know where its cell is in
the image, nor how far away, so it generalises badly (issue 15: 20.8 cm held-out translation
error against 25.4 cm for a constant guess). With ``pose_encoding="anchored"`` the same
``R + 4`` channels hold instead::

    [ R_rel (R) | du | dv | dz | log(s / z) ]

* ``du, dv``: offset, in cells, from the cell's sample pixel ``(j s + s // 2, i s + s // 2)`` to
  the projection of the object centre;
* ``dz``: the centre's depth minus the cell's *anchor depth* (the robust observed depth of
  :func:`anchor_depth`), in units of :data:`DEPTH_UNIT` (0.1 m);
* ``log(s / s_ref)``: log of the scale (bounding-box diagonal, m) over a reference: the
  median training scale of the object's class (``scale_encoding="class_prior"``, the default:
  the head learns a residual from the start) or the centre's depth (``"apparent"``: the
  object's apparent size, which the image shows directly);
* ``R_rel = R_ray^T R``: the rotation relative to the viewing ray (allocentric), where
  ``R_ray`` is the smallest rotation taking the camera's +z axis onto the ray through the
  centre (:func:`ray_rotation`): an object that looks the same in two places of the image has
  the same target.

Decoding (:func:`decode_anchored`) inverts it exactly: ``z = z_a + 0.1 dz``,
``t = z K^-1 [u + s du, v + s dv, 1]``, ``s = s_ref exp(c)``, ``R = R_ray(t) R_rel``, with the
class read from the segmentation (at training, the owner's class). It needs the
network's input depth and its intrinsics (:class:`PoseAnchor`): the predictor has both.

Anchor depth: the median of the valid (> 0) input depth pixels of the cell's s x s block;
where the block has none (a hole, a sensor dropout), of the 3s x 3s block around it; where that
has none either, of the whole image; :data:`FALLBACK_DEPTH` for an image with no depth at all.
A median rather than a mean: at an object's edge a block holds object and background pixels,
and the median is one of them, not a point in mid-air between them; the target is encoded with
the same statistic, so the network learns the offset from whatever the anchor is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from scenegrasp.encoding.pose_channels import PoseParts
from scenegrasp.encoding.rotation import (
    rotation_channels,
    rotation_from_output,
    rotation_to_output,
)

__all__ = [
    "DEPTH_UNIT",
    "FALLBACK_DEPTH",
    "POSE_ENCODINGS",
    "PoseAnchor",
    "anchor_depth",
    "anchor_for",
    "anchored_targets_at",
    "check_pose_encoding",
    "decode_anchor",
    "decode_anchored",
    "encode_anchored",
    "ray_rotation",
    "scale_reference",
]

#: ``"absolute"``: the paper's (t in metres, camera frame; scale in metres); ``"anchored"``:
#: see the module docstring.
POSE_ENCODINGS = ("absolute", "anchored")
#: Unit of the ``dz`` channel (m): depth offsets of a few cm become O(0.1-1) like the others.
DEPTH_UNIT = 0.1
#: Anchor depth (m) of an image without a single depth reading.
FALLBACK_DEPTH = 1.0


def check_pose_encoding(value: str) -> str:
    """``value`` if it is one of :data:`POSE_ENCODINGS`, else a ``ValueError`` naming them."""
    if value not in POSE_ENCODINGS:
        raise ValueError(f"pose_encoding must be one of {POSE_ENCODINGS}, got {value!r}")
    return value


@dataclass(frozen=True)
class PoseAnchor:
    """What decoding an anchored pose field needs besides the network's outputs.

    Attributes:
        depth: (B, 1, H, W) the network's input depth (m, 0 = no reading).
        intrinsics: (B, 3, 3) the pinhole matrices of those images.
        anchored: the pose channels are anchored (else absolute; the anchor then serves the
            NOCS fit only).
        nocs_pose: fit poses to the network's ``nocs`` map (``"rotation"`` or ``"all"``, see
            :mod:`~scenegrasp.encoding.nocs_fit`); ``None``: no fit.
        scale_prior: (num_classes,) the scale reference (m) per class id; ``None``: the scale
            channel is relative to the centre's depth.
    """

    depth: Tensor
    intrinsics: Tensor
    anchored: bool = True
    nocs_pose: str | None = None
    scale_prior: Tensor | None = None

    def __post_init__(self) -> None:
        d, k = self.depth, self.intrinsics
        if d.ndim != 4 or d.shape[1] != 1:
            raise ValueError(f"anchor depth must be (B, 1, H, W), got {tuple(d.shape)}")
        if k.shape != (d.shape[0], 3, 3):
            raise ValueError(
                f"anchor intrinsics must be (B, 3, 3) with B = {d.shape[0]}, got {tuple(k.shape)}"
            )


def _batch_intrinsics(depth: Tensor, intrinsics: Tensor | Any) -> Tensor:
    """(B, 3, 3) intrinsics on ``depth``'s device and dtype from (B, 3, 3) or one (3, 3)."""
    k = torch.as_tensor(intrinsics, dtype=depth.dtype, device=depth.device)
    return k.expand(depth.shape[0], 3, 3) if k.ndim == 2 else k


def anchor_for(
    pose_encoding: str,
    depth: Tensor,
    intrinsics: Tensor | Any,
    scale_prior: Tensor | None = None,
) -> PoseAnchor | None:
    """The :class:`PoseAnchor` a decoder of ``pose_encoding`` needs (``None`` for absolute).

    ``intrinsics``: (B, 3, 3) or one (3, 3) matrix (any array-like) for the whole batch;
    ``scale_prior``: the per-class scale references of a ``class_prior`` scale channel.
    """
    if check_pose_encoding(pose_encoding) == "absolute":
        return None
    return PoseAnchor(depth, _batch_intrinsics(depth, intrinsics), scale_prior=scale_prior)


def decode_anchor(
    config: Any, depth: Tensor, intrinsics: Tensor | Any, scale_prior: Tensor | None = None
) -> PoseAnchor | None:
    """What decoding the outputs of a network with ``config`` (a ``SceneGraspNetConfig``) needs
    besides the outputs: ``None`` for absolute channels without a NOCS head. ``scale_prior``:
    the network's ``scale_prior`` buffer (``class_prior`` scale encoding)."""
    anchored = check_pose_encoding(config.pose_encoding) == "anchored"
    nocs_pose = config.nocs_pose if getattr(config, "nocs_head", False) else None
    if not anchored and nocs_pose is None:
        return None
    prior = scale_prior if anchored and config.scale_encoding == "class_prior" else None
    if anchored and config.scale_encoding == "class_prior" and prior is None:
        raise ValueError("a class_prior scale encoding needs the network's scale_prior buffer")
    return PoseAnchor(depth, _batch_intrinsics(depth, intrinsics), anchored, nocs_pose, prior)


def anchor_depth(
    depth: Tensor, batch: Tensor, cell_v: Tensor, cell_u: Tensor, stride: int
) -> Tensor:
    """The robust observed depth (m) of N cells; see the module docstring.

    Args:
        depth: (B, 1, H, W) metres, 0 (or non-finite) = no reading.
        batch, cell_v, cell_u: (N,) int64 image index, cell row and cell column.
        stride: pixels per cell.

    Returns:
        (N,) metres, > 0.
    """
    s = int(stride)
    d = depth[:, 0]
    valid = torch.isfinite(d) & (d > 0)
    d = torch.where(valid, d, torch.full_like(d, float("nan")))
    padded = torch.nn.functional.pad(d, (s, s, s, s), value=float("nan"))
    offsets = torch.arange(3 * s, device=depth.device)
    rows = (cell_v * s)[:, None] + offsets  # padded coordinates: block starts one cell up
    cols = (cell_u * s)[:, None] + offsets
    window = padded[batch[:, None, None], rows[:, :, None], cols[:, None, :]]  # (N, 3s, 3s)
    inner = window[:, s : 2 * s, s : 2 * s].reshape(window.shape[0], s * s)
    z = torch.nanmedian(inner, dim=1).values
    wide = torch.nanmedian(window.reshape(window.shape[0], 9 * s * s), dim=1).values
    z = torch.where(torch.isnan(z), wide, z)
    if bool(torch.isnan(z).any()):
        flat = d.flatten(1)
        image = torch.nanmedian(flat, dim=1).values
        image = torch.where(torch.isnan(image), torch.full_like(image, FALLBACK_DEPTH), image)
        z = torch.where(torch.isnan(z), image[batch], z)
    return z


def ray_rotation(ray: Tensor, eps: float = 1e-12) -> Tensor:
    """(N, 3) directions with z > 0 -> (N, 3, 3) the smallest rotations taking +z onto them.

    Rodrigues with ``k = e_z x r`` (unnormalised) and ``c = r_z``:
    ``R = I + [k]_x + [k]_x^2 / (1 + c)``, exact and smooth for every ray in front of the camera.
    """
    r = ray / ray.norm(dim=-1, keepdim=True).clamp_min(eps)
    x, y, c = r.unbind(-1)
    zero = torch.zeros_like(x)
    # [k]_x for k = (-y, x, 0)
    kx = torch.stack(
        (
            torch.stack((zero, zero, x), -1),
            torch.stack((zero, zero, y), -1),
            torch.stack((-x, -y, zero), -1),
        ),
        dim=-2,
    )
    eye = torch.eye(3, dtype=r.dtype, device=r.device).expand_as(kx)
    return eye + kx + (kx @ kx) / (1.0 + c).clamp_min(eps)[:, None, None]


def _sample_pixels(cell_v: Tensor, cell_u: Tensor, stride: int, dtype: torch.dtype) -> Tensor:
    """(N, 2) (u, v) sample pixels of the cells (scene_targets' cell centres)."""
    s = int(stride)
    return torch.stack((cell_u * s + s // 2, cell_v * s + s // 2), dim=-1).to(dtype)


def encode_anchored(
    pose: PoseParts,
    cell_v: Tensor,
    cell_u: Tensor,
    z_anchor: Tensor,
    intrinsics: Tensor,
    stride: int,
    representation: str,
    scale_reference: Tensor | None = None,
) -> Tensor:
    """Absolute poses of N cells' owners -> (N, R + 4) anchored channels.

    Args:
        pose: rotation (N, 3, 3), translation (N, 3) m (z > 0), scale (N,) m (> 0).
        cell_v, cell_u: (N,) the cells the channels are read at.
        z_anchor: (N,) :func:`anchor_depth` of those cells.
        intrinsics: (N, 3, 3).
        stride: pixels per cell.
        representation: ``"9d"`` or ``"6d"``.
        scale_reference: (N,) m, the scale channel's reference; ``None``: the centre's depth.
    """
    t = pose.translation
    z = t[:, 2]
    projected = (intrinsics @ t[:, :, None])[:, :, 0]
    centre = projected[:, :2] / z[:, None]
    offset = (centre - _sample_pixels(cell_v, cell_u, stride, t.dtype)) / float(stride)
    dz = (z - z_anchor) / DEPTH_UNIT
    log_size = torch.log(pose.scale / (z if scale_reference is None else scale_reference))
    relative = ray_rotation(t).transpose(-1, -2) @ pose.rotation
    return torch.cat(
        (rotation_to_output(relative, representation), offset, dz[:, None], log_size[:, None]),
        dim=-1,
    )


def decode_anchored(
    raw: Tensor,
    cell_v: Tensor,
    cell_u: Tensor,
    z_anchor: Tensor,
    intrinsics: Tensor,
    stride: int,
    representation: str,
    onnx_safe: bool = False,
    scale_reference: Tensor | None = None,
) -> PoseParts:
    """(N, R + 4) anchored channels -> absolute rotation (N, 3, 3), translation (N, 3) m and
    scale (N,) m; the inverse of :func:`encode_anchored` (arguments as there).

    A decoded depth ``z <= 0`` gives a scale ``<= 0``, which the detector drops.
    """
    r = rotation_channels(representation)
    if raw.shape[-1] != r + 4:
        raise ValueError(
            f"anchored pose must have R + 4 = {r + 4} values for rotation {representation!r}, "
            f"got shape {tuple(raw.shape)}"
        )
    relative = rotation_from_output(raw[:, :r], representation, onnx_safe=onnx_safe)
    offset, dz, log_size = raw[:, r : r + 2], raw[:, r + 2], raw[:, r + 3]
    z = z_anchor.to(raw.dtype) + DEPTH_UNIT * dz
    centre = _sample_pixels(cell_v, cell_u, stride, raw.dtype) + float(stride) * offset
    homogeneous = torch.cat((centre, torch.ones_like(z)[:, None]), dim=-1)
    ray = torch.linalg.solve(intrinsics.to(raw.dtype), homogeneous[:, :, None])[:, :, 0]
    translation = ray * z[:, None]
    reference = z if scale_reference is None else scale_reference.to(raw.dtype)
    scale = reference * torch.exp(log_size.clamp(max=20.0))
    rotation = ray_rotation(ray) @ relative
    return PoseParts(rotation, translation, scale)


def anchored_targets_at(
    pose_targets: Tensor,
    cells: Tensor,
    anchor: PoseAnchor,
    stride: int,
    representation: str,
    class_id: Tensor | None = None,
) -> Tensor:
    """(N, R + 4) anchored targets of N cells from the (B, 13, h, w) absolute target map.

    ``cells``: (N, 3) int64 (image, cell row, cell column); ``class_id``: (N,) the owners'
    classes (needed with ``anchor.scale_prior``).
    """
    b, i, j = cells.unbind(-1)
    flat = pose_targets.permute(0, 2, 3, 1)[b, i, j]  # (N, 13)
    parts = PoseParts(flat[:, :9].reshape(-1, 3, 3), flat[:, 9:12], flat[:, 12])
    z_a = anchor_depth(anchor.depth.to(flat.dtype), b, i, j, stride)
    return encode_anchored(
        parts, i, j, z_a, anchor.intrinsics.to(flat.dtype)[b], stride, representation,
        scale_reference(anchor, class_id),
    )  # fmt: skip


def scale_reference(anchor: PoseAnchor, class_id: Tensor | None) -> Tensor | None:
    """(N,) the scale references of N objects of ``class_id`` (``None`` without a prior)."""
    if anchor.scale_prior is None:
        return None
    if class_id is None:
        raise ValueError("a class_prior scale encoding needs the objects' class ids")
    prior = anchor.scale_prior
    return prior[class_id.clamp(0, prior.shape[0] - 1).to(prior.device)]
