"""Procedural bottles: one lathe solid (body, shoulder, neck, optional lip ring and cap).

Family: body profile cylindrical / tapered / rounded (barrel) / waisted / square-ish (a
superellipse cross-section that blends back to a circle through the shoulder), round / conical /
stepped shoulders, short to long necks, optional finish ring, screw cap or an open mouth, flat or
punted base. Units: body radius 1 before canonicalisation. Symmetry axis y, base at y = 0.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from ._params import ParamSampler, ParamValue, get_float, get_str
from ._shapes import arc, fillet_polyline, loft

SECTIONS = 64
BODY_STYLES = ("cylinder", "tapered", "rounded", "waisted", "square")
SHOULDER_STYLES = ("round", "conical", "stepped")


def sample(ps: ParamSampler) -> None:
    """Draw bottle parameters into ``ps.params`` (lengths in units of the body radius)."""
    style = ps.choice("body_style", BODY_STYLES, p=[0.3, 0.2, 0.2, 0.1, 0.2])
    ps.uniform("body_height", 1.6, 5.5)
    if style == "tapered":
        ps.uniform("taper", 0.75, 1.15)  # bottom radius / top radius
    elif style == "rounded":
        ps.uniform("bulge", 0.06, 0.2)
    elif style == "waisted":
        ps.uniform("bulge", -0.16, -0.06)
    if style == "square":
        ps.uniform("square_exponent", 3.5, 8.0)
    ps.uniform("bottom_fillet", 0.05, 0.3)
    ps.uniform("punt_depth", 0.0, 0.15)
    ps.choice("shoulder_style", SHOULDER_STYLES, p=[0.5, 0.3, 0.2])
    ps.uniform("shoulder_height", 0.25, 1.4)
    neck_r = ps.uniform("neck_radius", 0.2, 0.5)
    ps.uniform("neck_length", 0.15, 2.5)
    ps.uniform("neck_flare", 1.0, 1.3)  # neck base radius / neck top radius
    if ps.flag("has_lip", 0.5):
        ps.uniform("lip_width", 0.06, 0.18)
        ps.uniform("lip_height", 0.05, 0.15)
    if ps.flag("has_cap", 0.6):
        ps.uniform("cap_radius", 1.05, min(1.4, 0.9 / neck_r))  # x neck radius
        ps.uniform("cap_height", 0.25, 1.0)
    else:
        ps.uniform("mouth_wall", 0.15, 0.35)  # x neck radius
        ps.uniform("mouth_depth", 0.2, 0.8)  # x neck length


def _body_radius(params: Mapping[str, ParamValue], s: np.ndarray) -> np.ndarray:
    """Body radius at relative height s in [0, 1] (radius 1 at the top for tapered bodies)."""
    style = get_str(params, "body_style")
    r = np.ones_like(s)
    if style == "tapered":
        r = get_float(params, "taper") + (1.0 - get_float(params, "taper")) * s
    elif style in ("rounded", "waisted"):
        r = 1.0 + get_float(params, "bulge") * np.sin(np.pi * s)
    return r


def build(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Bottle solid (not canonicalised), base at y = 0, symmetry axis y."""
    hb = get_float(params, "body_height")
    square = get_str(params, "body_style") == "square"
    n_body = get_float(params, "square_exponent") if square else 2.0
    r0 = float(_body_radius(params, np.array([0.0]))[0])
    r_top = float(_body_radius(params, np.array([1.0]))[0])
    fb = get_float(params, "bottom_fillet") * min(r0, 1.0)

    pts: list[np.ndarray] = []
    exps: list[np.ndarray] = []

    def add(p: np.ndarray, e: float | np.ndarray) -> None:
        pts.append(p)
        exps.append(np.broadcast_to(np.asarray(e, dtype=float), (len(p),)))

    # base: a punt (concave push-up) or flat, then the rounded bottom edge
    punt = get_float(params, "punt_depth")
    r_punt = 0.6 * (r0 - fb)
    rr = np.linspace(0.0, r_punt, 8)
    add(np.column_stack([rr, punt * (0.5 + 0.5 * np.cos(np.pi * rr / r_punt))]), n_body)
    if punt <= 1e-9:
        pts[-1] = pts[-1][[0, -1]]
        exps[-1] = exps[-1][[0, -1]]
    r_wall0 = float(_body_radius(params, np.array([fb / hb]))[0])
    add(arc((r_wall0 - fb, fb), fb, -np.pi / 2, 0.0, 7), n_body)
    # body wall
    s = np.linspace(fb / hb, 1.0, 24)[1:]
    add(np.column_stack([_body_radius(params, s), s * hb]), n_body)

    # shoulder: quarter superellipse from the body top to the neck base
    neck_r = get_float(params, "neck_radius")
    neck_r0 = min(neck_r * get_float(params, "neck_flare"), 0.85 * r_top)
    hs = get_float(params, "shoulder_height")
    n_sh = {"round": 2.0, "conical": 1.0, "stepped": 5.0}[get_str(params, "shoulder_style")]
    th = np.linspace(0.0, np.pi / 2, 18)[1:]
    e = 2.0 / n_sh
    sh = np.column_stack(
        [
            neck_r0 + (r_top - neck_r0) * np.cos(th) ** e,
            hb + hs * np.sin(th) ** e,
        ]
    )
    add(sh, n_body + (2.0 - n_body) * th / (np.pi / 2))

    # neck (may flare towards its base), lip ring, then cap or open mouth
    y_neck0 = hb + hs
    neck_len = get_float(params, "neck_length")
    top = y_neck0 + neck_len
    has_cap = int(params.get("has_cap", 0)) == 1
    corners: list[list[float]] = []  # outline above the neck base, filleted below
    radii: list[float] = []  # one fillet radius per corner except the last
    cap_h = get_float(params, "cap_height") if has_cap else 0.0
    skirt = min(0.15 * cap_h, 0.5 * neck_len)  # how far the cap reaches down over the neck
    if int(params.get("has_lip", 0)) == 1:
        lh = min(get_float(params, "lip_height"), (0.95 * neck_len - skirt) / 1.6)
        lw = min(get_float(params, "lip_width"), 0.9 * r_top - neck_r)
        y_a = top - skirt - 1.6 * lh
        corners += [[neck_r, y_a], [neck_r + lw, y_a + 0.5 * lh], [neck_r + lw, y_a + lh]]
        corners += [[neck_r, y_a + 1.4 * lh]]
        radii += [0.0, 0.3 * lh, 0.3 * lh, 0.0]
    if has_cap:
        cap_r = get_float(params, "cap_radius") * neck_r
        y_cap0, y_cap1 = top - skirt, top - skirt + cap_h
        corners += [[neck_r, y_cap0], [cap_r, y_cap0], [cap_r, y_cap1], [0.0, y_cap1]]
        radii += [0.0, 0.08 * cap_h, 0.2 * cap_h]
    else:
        # open mouth: a bore down the neck, unless its wall would be thinner than 1.5 % of
        # the bbox diagonal (too thin for the labeller's grids); then the top stays closed
        r_max = float(np.max(np.vstack(pts)[:, 0]))
        diag = float(np.sqrt(8 * r_max**2 + top**2))
        wall = max(get_float(params, "mouth_wall") * neck_r, 0.015 * diag)
        depth = get_float(params, "mouth_depth") * neck_len
        if neck_r - wall >= 0.3 * neck_r:
            corners += [[neck_r, top], [neck_r - wall, top], [neck_r - wall, top - depth]]
            corners += [[0.0, top - depth]]
            radii += [0.4 * wall, 0.2 * wall, 0.0]
        else:
            corners += [[neck_r, top], [0.0, top]]
            radii += [0.3 * neck_r]
    start = np.array([[neck_r0, y_neck0]])
    outline = np.vstack([start, np.asarray(corners)])
    fil = fillet_polyline(outline, radii, n_arc=5)
    add(fil[1:], 2.0)

    profile = np.vstack(pts)
    exponents = np.concatenate(exps)
    return loft(profile, SECTIONS, exponents)
