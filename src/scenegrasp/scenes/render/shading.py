"""Procedural textures and ambient + Lambert + Blinn-Phong shading of the primary hits."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import numpy as np

from scenegrasp.scenes.render.inputs import Appearance, BackgroundSurface, Lighting
from scenegrasp.scenes.render.raycast import _Hits, _put_rows, _take_rows

_NOISE_PERIOD = 32  # lattice cells before the value noise repeats, per axis


@functools.lru_cache(maxsize=32)
def _noise_lattice(seed: int) -> np.ndarray:
    """Random lattice values in [0, 1) of the value noise, packed for 4 gathers per point.

    Entry ``(x * (P + 1) + y) * P + z`` (``x, y`` in ``0..P``, ``z`` in ``0..P-1``) holds the
    float32 pair ``(L[x, y, z], L[x, y, z + 1])`` of the periodic ``P^3`` lattice ``L`` as one
    8-byte item, so one gather fetches both ends of a cell edge along z.
    """
    p = _NOISE_PERIOD
    lattice = np.random.default_rng(seed).random((p, p, p), dtype=np.float32)
    wrap = np.arange(p + 1) % p
    padded = lattice[np.ix_(wrap, wrap, wrap)]  # (P+1)^3, periodic
    pairs = np.stack([padded[:, :, :-1], padded[:, :, 1:]], axis=-1)  # (P+1, P+1, P, 2)
    packed = np.ascontiguousarray(pairs).view(np.float64).reshape(-1)
    packed.flags.writeable = False
    return packed


def _value_noise(q: np.ndarray, seed: int) -> np.ndarray:
    """(K, 3) points -> (K,) float32 smooth value noise in [0, 1] (smoothstep-eased trilinear)."""
    p = _NOISE_PERIOD
    packed = _noise_lattice(seed)
    qt = np.ascontiguousarray(q.T, dtype=np.float32)  # (3, K): contiguous rows are faster
    base = np.floor(qt)
    f = qt - base
    f *= f * (3.0 - 2.0 * f)
    i = base.astype(np.int32) & (p - 1)  # periodic lattice; & also wraps negative cells
    cell = (i[0] * (p + 1) + i[1]) * p + i[2]

    def along_z(dx: int, dy: int) -> np.ndarray:
        ends = packed[cell + (dx * (p + 1) + dy) * p].view(np.float32).reshape(-1, 2)
        return ends[:, 0] + f[2] * (ends[:, 1] - ends[:, 0])

    z00, z01, z10, z11 = along_z(0, 0), along_z(0, 1), along_z(1, 0), along_z(1, 1)
    x0 = z00 + f[1] * (z01 - z00)
    x1 = z10 + f[1] * (z11 - z10)
    return x0 + f[0] * (x1 - x0)


def texture_weight(appearance: Appearance, coords: np.ndarray) -> np.ndarray:
    """Blend weight of ``texture_color`` (1) against ``color`` (0) at texture coordinates.

    Args:
        appearance: the surface's appearance.
        coords: (K, 3) texture coordinates (canonical for instances, metres for backgrounds).
    Returns:
        (K,) float32 in [0, 1]: 0/1 for stripes and checker, smooth for noise, 0 for plain.
    """
    q = np.asarray(coords, dtype=np.float32) * np.float32(appearance.texture_scale)
    if appearance.texture == "plain":
        return np.zeros(len(q), dtype=np.float32)
    if appearance.texture == "stripes":
        band = np.floor(2.0 * q[:, appearance.texture_axis]).astype(np.int64)
        return (band & 1).astype(np.float32)
    if appearance.texture == "checker":
        cells = np.floor(2.0 * q).astype(np.int64)
        return ((cells[:, 0] + cells[:, 1] + cells[:, 2]) & 1).astype(np.float32)
    return _value_noise(q, appearance.seed)


def _albedo(
    hits: _Hits,
    n_objects: int,
    appearances: Sequence[Appearance],
    background: Sequence[BackgroundSurface],
    coord: np.ndarray,
) -> np.ndarray:
    """(N, 3) float32 albedo of every pixel (garbage at misses).

    ``coord`` (N, 3) holds the canonical coordinates of the instance hits: instance textures are
    evaluated on them, background textures on the (texture-frame) hit points.
    """
    base = np.array([a.color for a in appearances] + [(0.0, 0.0, 0.0)], dtype=np.float32)
    albedo = np.take(base, hits.surface, axis=0)
    for k, app in enumerate(appearances):
        if app.texture == "plain":
            continue
        idx = hits.pixels(k)
        if not len(idx):
            continue
        if k < n_objects:
            tex = _take_rows(coord, idx)
        else:
            tex = background[k - n_objects].texture_coords(_take_rows(hits.points, idx))
        w = texture_weight(app, tex)
        step = np.asarray(app.texture_color, dtype=np.float32) - base[k]
        if app.texture in ("stripes", "checker"):  # weights 0 (albedo as is) or 1: one colour
            _put_rows(albedo, idx[w > 0], base[k] + np.float32(1.0) * step)
        else:
            _put_rows(albedo, idx, base[k] + w[:, None] * step)
    return albedo


# ------------------------------------------------------------------------------ shading
def _columns(a: np.ndarray, idx: np.ndarray) -> list[np.ndarray]:
    """Rows ``idx`` (K,) of an (N, 3) array as 3 contiguous (K,) columns (fast elementwise math)."""
    return [a[:, c].take(idx) for c in range(3)]


def _normalize(v: list[np.ndarray], floor: float = 0.0) -> None:
    """Scale 3 columns (K,) in place to unit length (lengths below ``floor`` count as it)."""
    length = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])  # the order of np.linalg.norm
    if floor > 0:
        np.maximum(length, floor, out=length)
    for c in v:
        c /= length


def _shade(
    hits: _Hits,
    albedo: np.ndarray,
    appearances: Sequence[Appearance],
    lighting: Lighting,
    shadow: Callable[[np.ndarray, np.ndarray], None] | None,
) -> np.ndarray:
    """(N, 3) float32 linear RGB: albedo (ambient + sum_i I_i max(0, n.l_i) V_i) + white specular.

    ``V_i`` is 1 where the shadow ray towards light ``i`` escapes the scene, and always 1 without
    ``shadow`` (which zeroes ``n.l_i`` (N,) in place where it does not, given the float32 light
    direction). Highlights are computed only on the lit pixels of surfaces with
    ``specular > 0``.
    """
    n, p = hits.normals, hits.points
    diffuse = np.full(len(p), lighting.ambient, dtype=np.float32)
    spec_of = np.array([a.specular for a in appearances] + [0.0], dtype=np.float32)
    shin_of = np.array([a.shininess for a in appearances] + [1.0], dtype=np.float32)
    shiny = np.flatnonzero(spec_of[hits.surface] > 0)
    specular = np.zeros(len(shiny), dtype=np.float32)
    if len(shiny):
        eye = [-c for c in _columns(p, shiny)]  # (K,) each: unit vectors towards the camera
        _normalize(eye)
        n_shiny = _columns(n, shiny)
        w_shiny, e_shiny = spec_of[hits.surface[shiny]], shin_of[hits.surface[shiny]]
    for direction, intensity in lighting.unit_lights():
        if intensity == 0:
            continue
        l32 = direction.astype(np.float32)
        ndl = n @ l32  # (N,), 0 at misses (zero normals)
        if shadow is not None:
            shadow(ndl, l32)
        diffuse += np.float32(intensity) * np.maximum(ndl, 0.0)
        if len(shiny):
            weight = np.float32(intensity) * w_shiny
            specular += _highlight(ndl[shiny], n_shiny, eye, l32, weight, e_shiny)
    rgb = albedo * diffuse[:, None]
    if len(shiny):
        _put_rows(rgb, shiny, _take_rows(rgb, shiny) + specular[:, None])
    return rgb


def _highlight(
    ndl: np.ndarray,
    normals: list[np.ndarray],
    eye: list[np.ndarray],
    light: np.ndarray,
    weight: np.ndarray,
    exponent: np.ndarray,
) -> np.ndarray:
    """(K,) float32 Blinn-Phong term ``weight * max(0, n.h)^exponent`` of one light (0 where
    ``ndl`` (K,) <= 0), from 3 columns (K,) of unit normals and unit eye vectors; ``weight``
    (K,) is the light's intensity times the specular weight."""
    out = np.zeros(len(ndl), dtype=np.float32)
    lit = np.flatnonzero(ndl > 0)
    if not len(lit):
        return out
    half = [e.take(lit) + light[c] for c, e in enumerate(eye)]
    _normalize(half, floor=1e-12)
    ndh = normals[0].take(lit) * half[0]
    ndh += normals[1].take(lit) * half[1]
    ndh += normals[2].take(lit) * half[2]
    np.maximum(ndh, 0.0, out=ndh)
    out[lit] = weight[lit] * ndh ** exponent[lit]
    return out
