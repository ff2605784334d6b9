"""Poses from a predicted NOCS map: each detection's pixels, fitted to the observed depth.

The NOCS paper's recipe, batched over the detections of an image in torch (any device):

1. **The object's pixels** (:func:`object_pixels`): pixels whose segmentation argmax is the
   detection's class, with a depth reading, within the detection's projected radius of its peak
   (``f * 0.5 * scale / z`` from the pose head's scale and depth, times ``radius_factor``) and
   within ``scale`` of its depth. At most ``max_points`` of them, drawn at random (a seeded
   generator: the same frame gives the same fit).
2. **A similarity by RANSAC** (:func:`fit_similarity`): ``hypotheses`` Umeyama fits of 4 random
   correspondences (canonical point -> back-projected depth point), each scored by its inliers
   (residual below ``inlier_fraction`` x the head's scale, at least ``min_inlier_m``); the
   best is refitted on its inliers twice.

A fit with fewer than ``min_points`` pixels or inliers is not used (the detection keeps the pose
head's values: ``valid`` False). The pose convention is the stage-2 one,
``p_cam = t + R (s p)``, with ``p`` in the unit-diagonal canonical frame, so the fitted
similarity's scale is the object's metric scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["NocsFit", "NocsFitConfig", "fit_detections", "fit_similarity", "object_pixels",
           "umeyama_weighted"]  # fmt: skip


@dataclass(frozen=True)
class NocsFitConfig:
    """Settings of the NOCS-map fit (see the module docstring)."""

    max_points: int = 256
    hypotheses: int = 64
    radius_factor: float = 1.2
    inlier_fraction: float = 0.08
    min_inlier_m: float = 0.01
    min_points: int = 12
    seed: int = 0


@dataclass
class NocsFit:
    """K fitted similarities: rotation (K, 3, 3), translation (K, 3), scale (K,), valid (K,)."""

    rotation: Tensor
    translation: Tensor
    scale: Tensor
    valid: Tensor


def umeyama_weighted(src: Tensor, dst: Tensor, weight: Tensor, eps: float = 1e-9) -> NocsFit:
    """Weighted least-squares similarity ``dst ~ t + s R src`` (Umeyama 1991), batched.

    Args:
        src, dst: (..., P, 3).
        weight: (..., P) >= 0.

    Returns:
        rotation (..., 3, 3) (det +1), translation (..., 3), scale (...,); ``valid`` is where
        the weights sum to more than 0 and the source points are not all one point.
    """
    w = weight.to(src.dtype)
    total = w.sum(-1, keepdim=True).clamp_min(eps)  # (..., 1)
    mu_s = (w[..., None] * src).sum(-2) / total
    mu_d = (w[..., None] * dst).sum(-2) / total
    cs, cd = src - mu_s[..., None, :], dst - mu_d[..., None, :]
    cov = torch.einsum("...p,...pi,...pj->...ij", w, cd, cs) / total[..., None]
    var = (w * (cs * cs).sum(-1)).sum(-1) / total[..., 0]
    u, d, vt = torch.linalg.svd(cov)
    sign = torch.sign(torch.linalg.det(u) * torch.linalg.det(vt))
    sign = torch.where(sign == 0, torch.ones_like(sign), sign)
    diag = torch.stack((torch.ones_like(sign), torch.ones_like(sign), sign), dim=-1)
    rotation = u @ (diag[..., :, None] * vt)
    scale = (d * diag).sum(-1) / var.clamp_min(eps)
    translation = mu_d - scale[..., None] * (rotation @ mu_s[..., None])[..., 0]
    valid = (weight.sum(-1) > 0) & (var > eps)
    return NocsFit(rotation, translation, scale, valid)


def fit_similarity(
    src: Tensor, dst: Tensor, mask: Tensor, threshold: Tensor, config: NocsFitConfig
) -> NocsFit:
    """RANSAC similarity of K point sets, batched.

    Args:
        src, dst: (K, P, 3) canonical and camera points.
        mask: (K, P) bool, which points exist.
        threshold: (K,) inlier residual (m).
        config: hypotheses, minimum inliers, seed.
    """
    k = mask.shape[0]
    gen = torch.Generator(device="cpu").manual_seed(config.seed)
    weights = mask.to(src.dtype).cpu() + 1e-12  # multinomial needs a positive row sum
    samples = torch.multinomial(weights, 4 * config.hypotheses, replacement=True, generator=gen)
    samples = samples.to(src.device).view(k, config.hypotheses, 4)
    pick = torch.arange(k, device=src.device)[:, None, None]
    hyp = umeyama_weighted(src[pick, samples], dst[pick, samples],
                           mask[pick, samples].to(src.dtype))  # fmt: skip
    predicted = hyp.translation[:, :, None] + hyp.scale[:, :, None, None] * torch.einsum(
        "khij,kpj->khpi", hyp.rotation, src
    )
    residual = (predicted - dst[:, None]).norm(dim=-1)  # (K, H, P)
    inlier = (residual < threshold[:, None, None]) & mask[:, None] & hyp.valid[:, :, None]
    best = inlier.sum(-1).argmax(-1)  # (K,)
    chosen = inlier[torch.arange(k, device=src.device), best]  # (K, P)
    fit = umeyama_weighted(src, dst, chosen.to(src.dtype))
    for _ in range(2):
        moved = fit.translation[:, None] + fit.scale[:, None, None] * (
            src @ fit.rotation.transpose(-1, -2)
        )
        chosen = ((moved - dst).norm(dim=-1) < threshold[:, None]) & mask
        fit = umeyama_weighted(src, dst, chosen.to(src.dtype))
    fit.valid = fit.valid & (chosen.sum(-1) >= config.min_points) & (fit.scale > 0)
    return fit


def object_pixels(
    class_id: Tensor,
    peaks: Tensor,
    depth_hint: Tensor,
    scale_hint: Tensor,
    segmentation: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: NocsFitConfig,
) -> tuple[Tensor, Tensor]:
    """The pixels each of K detections fits its pose to.

    Args:
        class_id: (K,) detected classes.
        peaks: (K, 2) int64 (v, u) peak pixels.
        depth_hint, scale_hint: (K,) the pose head's centre depth and scale (m).
        segmentation: (C, H, W) logits; depth: (H, W) m; intrinsics: (3, 3).

    Returns:
        (K, P) int64 flat pixel indices (row-major) and (K, P) bool, which exist.
    """
    h, w = depth.shape
    labels = segmentation.argmax(0).flatten()  # (H W,)
    z = depth.flatten()
    vv = torch.arange(h, device=depth.device).repeat_interleave(w)
    uu = torch.arange(w, device=depth.device).repeat(h)
    f = 0.5 * (intrinsics[0, 0] + intrinsics[1, 1])
    radius = config.radius_factor * f * 0.5 * scale_hint / depth_hint.clamp_min(1e-3)  # (K,)
    dv = vv[None].to(depth.dtype) - peaks[:, :1].to(depth.dtype)
    du = uu[None].to(depth.dtype) - peaks[:, 1:].to(depth.dtype)
    member = (
        (labels[None] == class_id[:, None])
        & (z[None] > 0)
        & (dv * dv + du * du <= (radius * radius)[:, None])
        & ((z[None] - depth_hint[:, None]).abs() <= scale_hint[:, None])
    )  # (K, H W)
    gen = torch.Generator(device="cpu").manual_seed(config.seed)
    noise = torch.rand(member.shape, generator=gen).to(depth.device)
    score = torch.where(member, noise, torch.full_like(noise, -1.0))
    p = min(config.max_points, member.shape[1])
    top, index = score.topk(p, dim=1)
    return index, top >= 0


def fit_detections(
    class_id: Tensor,
    peaks: Tensor,
    translation: Tensor,
    scale: Tensor,
    segmentation: Tensor,
    nocs: Tensor,
    depth: Tensor,
    intrinsics: Tensor,
    config: NocsFitConfig | None = None,
) -> NocsFit:
    """The NOCS-map similarity of K detections of one image (see the module docstring).

    Args:
        class_id, peaks, translation (K, 3), scale (K,): the detections (pose head values).
        segmentation: (C, H, W); nocs: (3, H, W); depth: (H, W) the network's input (m);
        intrinsics: (3, 3).
    """
    cfg = config if config is not None else NocsFitConfig()
    index, exists = object_pixels(class_id, peaks, translation[:, 2], scale, segmentation,
                                  depth, intrinsics, cfg)  # fmt: skip
    w = depth.shape[1]
    v = torch.div(index, w, rounding_mode="floor").to(depth.dtype)
    u = (index % w).to(depth.dtype)
    z = depth.flatten()[index]
    k = intrinsics.to(depth.dtype)
    x = (u - k[0, 2]) * z / k[0, 0]
    y = (v - k[1, 2]) * z / k[1, 1]
    dst = torch.stack((x, y, z), dim=-1)  # (K, P, 3)
    src = nocs.flatten(1).T[index]  # (K, P, 3)
    threshold = (cfg.inlier_fraction * scale).clamp_min(cfg.min_inlier_m)
    return fit_similarity(src.to(depth.dtype), dst, exists, threshold, cfg)
