"""Rotation heads of the scene network: raw channels <-> rotation matrices (REFERENCE section 5).

Two representations of the rotation part of the stride-8 pose field:

``"9d"`` (9 channels, the paper's and the stage-2 targets' layout)
    The 3x3 matrix row-major, ``raw[..., 3 i + j] = R[i, j]``. Decoding projects it onto the
    nearest rotation in the Frobenius norm (special orthogonal Procrustes)::

        M = U S V^T,   R = U diag(1, 1, det(U V^T)) V^T

    so the result is always a rotation (det +1), also for reflections and rank-deficient inputs.
    The public code uses the raw matrix as it comes (not orthonormal); we always project.

``"6d"`` (6 channels, Zhou et al. 2019, "On the continuity of rotation representations")
    The first two COLUMNS of R, ``raw = [c1 (3), c2 (3)] = [R[:, 0], R[:, 1]]``. Decoding is
    Gram-Schmidt: ``b1 = c1 / |c1|``, ``b2 = normalize(c2 - <b1, c2> b1)``, ``b3 = b1 x b2``,
    ``R = [b1, b2, b3]`` (columns).

Every function takes arbitrary leading batch dimensions ``*B`` and is differentiable. Inputs must
be finite: the SVD raises on NaN/inf (torch's error), the other paths return NaN.

Numerical safety. The 9d backward is written out (:class:`_SpecialProcrustes`): its
denominators are sums of singular values ``s_i + s_j`` (with ``s_3`` signed by the det
correction), not the differences ``s_i^2 - s_j^2`` of the generic SVD backward, which are 0, so
NaN, at every exact rotation (all singular values 1), i.e. wherever a trained network's output
sits. The 6d Gram-Schmidt runs twice (the second pass removes the cancellation error of nearly
parallel columns) and falls back to a fixed axis for a zero ``c1`` and to an arbitrary
perpendicular for a ``c2`` parallel to ``c1``, so any finite input gives a rotation.

ONNX. ``torch.linalg.svd`` has no ONNX export. ``onnx_safe=True`` computes the same 9d
projection with matrix products only (:func:`nearest_rotation_quaternion`): the nearest rotation
is the unit quaternion ``q`` maximising ``q^T K(M) q`` for a symmetric traceless 4x4 ``K``
(Horn 1987; Bar-Itzhack 2000), i.e. ``K``'s dominant eigenvector, found by repeated squaring of
the shifted, trace-normalised ``K``. Unlike Newton/Bjorck iterations of the polar decomposition
it honours det +1 for reflections too (a polar factor of a matrix with det < 0 is a reflection).
Accuracy vs the SVD: after ``n`` squarings the eigenvector error is about ``rho^(2^n)`` with
``rho = 1 - 2 (s_2 + d s_3) / (lambda_1 + c)``, ``lambda_1 + c <= 2 sqrt(3) |M|_F``; with the
default 16 squarings that is below float rounding unless ``s_2 + d s_3 < 5e-4 |M|_F``, where the
projection itself is ill-conditioned (at 0 it is not unique; the reflection ``-R`` of a rotation
is such a case). Measured: float64, within 3e-13 of the SVD on 10^5 Gaussian 3x3 matrices (half
of them reflections); float32, within 2e-5 for rotations plus N(0, 0.3^2) noise and Gaussian
matrices with ``s_2 + d s_3 > 0.01 |M|_F``, which is float32's own conditioning (the float32 SVD
is off from the float64 one by as much). It is about 2x slower than the SVD on a CPU.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor
from torch.autograd.function import FunctionCtx, once_differentiable

ROTATION_REPRESENTATIONS: tuple[str, ...] = ("9d", "6d")
__all__ = [
    "DEFAULT_SQUARINGS",
    "nearest_rotation_quaternion",
    "nearest_rotation_svd",
    "quaternion_to_matrix",
    "rotation_channels",
    "rotation_from_6d",
    "rotation_from_output",
    "rotation_to_output",
]

_CHANNELS = {"9d": 9, "6d": 6}

#: Squarings of the shifted 4x4 matrix in :func:`nearest_rotation_quaternion` (power 2^16).
DEFAULT_SQUARINGS = 16


def rotation_channels(representation: str) -> int:
    """Channels of a rotation representation: ``"9d"`` -> 9, ``"6d"`` -> 6."""
    if representation not in _CHANNELS:
        raise ValueError(
            f"rotation representation must be one of {ROTATION_REPRESENTATIONS}, "
            f"got {representation!r}"
        )
    return _CHANNELS[representation]


def rotation_from_output(
    raw: Tensor, representation: str, onnx_safe: bool = False, eps: float = 1e-8
) -> Tensor:
    """Raw network channels (*B, C) -> rotation matrices (*B, 3, 3), always det +1.

    Args:
        raw: (*B, C) with C = :func:`rotation_channels` of ``representation``.
        representation: ``"9d"`` (row-major matrix, SVD projection) or ``"6d"`` (two columns,
            Gram-Schmidt); see the module docstring.
        onnx_safe: for ``"9d"``, project with matrix products only (no SVD, exportable to
            ONNX); same result to float rounding except at ill-conditioned inputs. ``"6d"``
            needs no SVD and ignores it.
        eps: floor of the norms and of the backward's denominators.
    """
    channels = rotation_channels(representation)
    if raw.shape[-1:] != (channels,):
        raise ValueError(
            f"raw rotation output must have shape (..., {channels}) for {representation!r}, "
            f"got {tuple(raw.shape)}"
        )
    if representation == "6d":
        return rotation_from_6d(raw, eps)
    matrix = raw.reshape(*raw.shape[:-1], 3, 3)
    if onnx_safe:
        return nearest_rotation_quaternion(matrix, eps=eps)
    return nearest_rotation_svd(matrix, eps)


def rotation_to_output(rotation: Tensor, representation: str) -> Tensor:
    """Rotation matrices (*B, 3, 3) -> the channels (*B, C) the network is trained to output.

    ``"9d"``: the 9 entries row-major (the stage-2 targets' layout); ``"6d"``: the first two
    columns ``[R[:, 0], R[:, 1]]``. :func:`rotation_from_output` inverts both exactly on
    rotations.
    """
    rotation_channels(representation)
    _check_matrices(rotation, "rotation")
    if representation == "9d":
        return rotation.reshape(*rotation.shape[:-2], 9)
    return torch.cat((rotation[..., :, 0], rotation[..., :, 1]), dim=-1)


def nearest_rotation_svd(matrix: Tensor, eps: float = 1e-8) -> Tensor:
    """(*B, 3, 3) -> the nearest rotations in the Frobenius norm, by SVD (det +1 always).

    The backward's denominators are floored at ``eps``: gradients stay finite (though large)
    where the projection is singular (``s_2 + d s_3 = 0``, e.g. the zero matrix).
    """
    _check_matrices(matrix, "matrix")
    flat = matrix.reshape(-1, 3, 3)
    out = _SpecialProcrustes.apply(flat, eps)
    assert isinstance(out, Tensor)
    return out.reshape(matrix.shape)


class _SpecialProcrustes(torch.autograd.Function):
    """R = U diag(1, 1, d) V^T with d = det(U V^T), and its gauge-invariant backward.

    With ``U' = U diag(1, 1, d)`` and ``S' = diag(s_1, s_2, d s_3)``, ``M = U' S' V^T`` and
    ``R = U' V^T``. Differentiating, ``dR = U' X V^T`` with X skew-symmetric,
    ``X_ij = (P_ij - P_ji) / (s'_i + s'_j)`` for ``P = U'^T dM V``, so for ``G = dL/dR``::

        dL/dM = U' K V^T,   K_ij = (H_ij - H_ji) / (s'_i + s'_j),   H = U'^T G V.

    ``s'_i + s'_j >= 0`` for i != j (singular values sorted); 0 only where R is not unique.
    """

    @staticmethod
    def forward(ctx: FunctionCtx, matrix: Tensor, eps: float) -> Tensor:
        u, s, vh = torch.linalg.svd(matrix)
        det = torch.linalg.det(u) * torch.linalg.det(vh)
        sign = torch.where(det < 0, -1.0, 1.0).to(matrix.dtype)
        flip = torch.ones_like(s)
        flip[:, 2] = sign
        u = u * flip.unsqueeze(-2)
        s = s * flip
        ctx.save_for_backward(u, s, vh)
        ctx.eps = eps  # type: ignore[attr-defined]
        return u @ vh

    @staticmethod
    @once_differentiable
    def backward(ctx: FunctionCtx, grad: Tensor) -> tuple[Tensor, None]:
        u, s, vh = ctx.saved_tensors  # type: ignore[attr-defined]
        h = u.mT @ grad @ vh.mT
        denom = (s.unsqueeze(-1) + s.unsqueeze(-2)).clamp_min(ctx.eps)  # type: ignore[attr-defined]
        k = (h - h.mT) / denom
        return u @ k @ vh, None


def nearest_rotation_quaternion(
    matrix: Tensor, n_squarings: int = DEFAULT_SQUARINGS, eps: float = 1e-8
) -> Tensor:
    """(*B, 3, 3) -> the nearest rotations, with matrix products only (ONNX-exportable).

    ``tr(R(q)^T M) = q^T K q`` for unit quaternions ``q``, so the nearest rotation is
    ``R(q*)`` for ``q*`` the dominant eigenvector of ``K`` (:func:`_horn_matrix`). ``K``'s
    eigenvalues lie in ``[-sqrt(3) |M|_F, sqrt(3) |M|_F]``, so
    ``A = K + sqrt(3) sqrt(|M|_F^2 + eps^2) I`` is positive definite and its largest eigenvalue
    is ``K``'s; ``A^(2^n)`` (trace-normalised after every squaring) is then close to
    ``q* q*^T``, and its column with the largest diagonal entry (``|q*_i| >= 1/2``) gives
    ``+-q*`` (the sign does not change ``R``). The loop has a fixed length: it
    unrolls in an export. Accuracy: see the module docstring.
    """
    _check_matrices(matrix, "matrix")
    if n_squarings < 0:
        raise ValueError(f"n_squarings must be >= 0, got {n_squarings}")
    k = _horn_matrix(matrix)
    eye = torch.eye(4, dtype=matrix.dtype, device=matrix.device)
    # sqrt(|M|^2 + eps^2) > |M|_F: a strict shift, and smooth at M = 0 (finite gradients).
    frob = (matrix.square().sum(dim=(-2, -1)) + eps * eps).sqrt()
    a = k + (math.sqrt(3.0) * frob)[..., None, None] * eye
    a = a / _trace(a)[..., None, None]
    for _ in range(n_squarings):
        a = a @ a
        a = a / _trace(a)[..., None, None]
    best = (a * eye).sum(dim=-1).argmax(dim=-1)
    index = best[..., None, None].expand(*a.shape[:-1], 1)
    q = torch.gather(a, -1, index).squeeze(-1)
    q = q / q.square().sum(dim=-1, keepdim=True).sqrt().clamp_min(eps)
    return quaternion_to_matrix(q)


def _trace(a: Tensor) -> Tensor:
    """(*B, n, n) -> (*B,) traces, as a masked sum (exports to ONNX without ``diagonal``)."""
    eye = torch.eye(a.shape[-1], dtype=a.dtype, device=a.device)
    return (a * eye).sum(dim=(-2, -1))


def _horn_matrix(m: Tensor) -> Tensor:
    """(*B, 3, 3) -> (*B, 4, 4) symmetric K with ``q^T K q = tr(R(q)^T M)``, q = (w, x, y, z)."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    rows = (
        (m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01),
        (m21 - m12, m00 - m11 - m22, m01 + m10, m02 + m20),
        (m02 - m20, m01 + m10, m11 - m00 - m22, m12 + m21),
        (m10 - m01, m02 + m20, m12 + m21, m22 - m00 - m11),
    )
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


def quaternion_to_matrix(q: Tensor) -> Tensor:
    """Unit quaternions (*B, 4) as (w, x, y, z) -> rotation matrices (*B, 3, 3)."""
    w, x, y, z = q.unbind(dim=-1)
    rows = (
        (w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z),
    )
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


def rotation_from_6d(raw: Tensor, eps: float = 1e-8) -> Tensor:
    """Zhou et al.'s 6D representation ``[c1, c2]`` (*B, 6) -> rotations (*B, 3, 3).

    Columns ``[b1, b2, b1 x b2]`` with ``b1 = c1 / |c1|`` (``e_x`` when ``|c1| <= eps``) and
    ``b2`` = ``c2`` made perpendicular to ``b1`` (twice) and normalised. Where that leaves less
    than ``eps + 64 float_eps |c2|`` (``c2`` zero or numerically parallel to ``c1``: what is left
    is rounding noise, not perpendicular to ``b1``), ``b2`` is an arbitrary unit perpendicular.
    """
    c1, c2 = raw[..., 0:3], raw[..., 3:6]
    e_x = torch.zeros_like(c1)
    e_x[..., 0] = 1.0
    b1 = _normalize_or(c1, e_x, eps, eps)
    u = c2 - _dot(b1, c2) * b1
    u = u - _dot(b1, u) * b1
    parallel = eps + 64 * torch.finfo(raw.dtype).eps * _norm(c2, eps)
    b2 = _normalize_or(u, _perpendicular(b1, eps), parallel, eps)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def _dot(a: Tensor, b: Tensor) -> Tensor:
    return (a * b).sum(dim=-1, keepdim=True)


def _norm(v: Tensor, eps: float) -> Tensor:
    """(*B, 3) -> (*B, 1) norms, floored at ``eps`` (finite gradients at 0)."""
    return v.square().sum(dim=-1, keepdim=True).clamp_min(eps * eps).sqrt()


def _normalize_or(v: Tensor, fallback: Tensor, threshold: Tensor | float, eps: float) -> Tensor:
    """``v / |v|`` where ``|v| > threshold``, ``fallback`` (unit) elsewhere; (*B, 3)."""
    norm = _norm(v, eps)
    return torch.where(norm > threshold, v / norm, fallback)


def _perpendicular(b: Tensor, eps: float) -> Tensor:
    """A unit vector perpendicular to the unit vectors ``b`` (*B, 3): ``b x e_x`` or ``b x e_y``.

    ``b x e_x`` has norm ``sqrt(1 - b_x^2) >= 0.43`` where ``|b_x| < 0.9``; elsewhere
    ``|b_y| <= 0.44`` and ``b x e_y`` has norm ``>= 0.89``.
    """
    e_x = torch.zeros_like(b)
    e_x[..., 0] = 1.0
    e_y = torch.zeros_like(b)
    e_y[..., 1] = 1.0
    axis = torch.where(b[..., 0:1].abs() < 0.9, e_x, e_y)
    p = torch.cross(b, axis, dim=-1)
    return p / _norm(p, eps)


def _check_matrices(matrix: Tensor, name: str) -> None:
    if not isinstance(matrix, Tensor) or matrix.shape[-2:] != (3, 3):
        got = tuple(matrix.shape) if isinstance(matrix, Tensor) else type(matrix).__name__
        raise ValueError(f"{name} must have shape (..., 3, 3), got {got}")
