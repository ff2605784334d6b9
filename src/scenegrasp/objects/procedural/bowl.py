"""Procedural bowls: one hollow lathe solid (outer wall, rim, inner wall offset inwards).

Family: shallow dishes to deep bowls, rounded (elliptic) to boxy (superelliptic) walls, straight
or flared (outward-leaning) rims, rounded or flat-cut rims, with or without a foot ring. Wall
thickness is a fraction of the bbox diagonal (>= 1.8 %, so the grasp labeller's rays and
signed-distance grid see a real wall). Units: rim radius about 1 before canonicalisation.
Symmetry axis y, base at y = 0, opening towards +y.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from ._params import ParamSampler, ParamValue, get_float, get_str
from ._shapes import arc, loft, offset_polyline

SECTIONS = 64
RIM_STYLES = ("round", "flat", "flange")


def sample(ps: ParamSampler) -> None:
    """Draw bowl parameters into ``ps.params`` (lengths in units of the bowl radius)."""
    ps.uniform("depth", 0.3, 0.95)  # height of the wall curve / radius
    ps.uniform("bottom_radius", 0.25, 0.6)  # flat part of the base / radius
    ps.uniform("wall_exponent", 2.0, 3.5)  # 2: elliptic wall, larger: boxier
    ps.uniform("flare", 0.0, 0.45)  # outward lean of the wall towards the rim
    ps.uniform("thickness", 0.018, 0.032)  # x bbox diagonal
    if ps.choice("rim_style", RIM_STYLES, p=[0.6, 0.2, 0.2]) == "flange":
        ps.uniform("flange_width", 0.08, 0.22)  # x radius; a flat, slightly upturned brim
    if ps.flag("has_foot", 0.55):
        ps.uniform("foot_radius", 0.32, 0.5)  # x rim radius
        ps.uniform("foot_height", 0.03, 0.09)  # x radius
        ps.uniform("foot_width", 1.0, 1.8)  # x wall thickness


def _outer_curve(params: Mapping[str, ParamValue], n: int = 40) -> np.ndarray:
    """Outer wall from the bottom centre to the rim, (n, 2) (r, y), before the foot lift."""
    rb = get_float(params, "bottom_radius")
    depth = get_float(params, "depth")
    e = 2.0 / get_float(params, "wall_exponent")
    flare = get_float(params, "flare")
    th = np.linspace(0.0, np.pi / 2, n)
    y = depth * (1.0 - np.cos(th) ** e)
    r = rb + (1.0 - rb) * np.sin(th) ** e + flare * y * (y / depth)
    curve = np.column_stack([r, y])
    if get_str(params, "rim_style") == "flange":
        # bend outwards over a quarter turn, then a flat brim rising slightly
        w = get_float(params, "flange_width")
        tangent = curve[-1] - curve[-2]
        alpha = np.arctan2(tangent[1], tangent[0])  # wall direction at the rim
        rad = 0.35 * w
        centre = curve[-1] + rad * np.array([np.sin(alpha), -np.cos(alpha)])  # right-hand side
        # turn clockwise until the brim rises 10 degrees above horizontal
        bend = arc(centre, rad, alpha + np.pi / 2, np.deg2rad(100.0), 8)[1:]
        s = np.linspace(0.0, 1.0, 6)[1:]
        brim = bend[-1] + np.column_stack([s * 0.65 * w, 0.08 * w * s])
        curve = np.vstack([curve, bend, brim])
    return np.vstack([[0.0, 0.0], curve])


def build(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Bowl solid (not canonicalised), base at y = 0, symmetry axis y, opening up."""
    outer = _outer_curve(params)
    has_foot = int(params.get("has_foot", 0)) == 1
    foot_h = get_float(params, "foot_height") if has_foot else 0.0
    outer[:, 1] += foot_h
    r_max = float(outer[:, 0].max())
    height = float(outer[-1, 1])
    diag = float(np.sqrt(2 * (2 * r_max) ** 2 + height**2))
    t = get_float(params, "thickness") * diag
    # the wall's inner surface: offset the outer curve inwards (left normal of the r-increasing
    # curve points up/inwards); keep its points off the axis except for the bottom centre
    inner = offset_polyline(outer, t)
    inner = inner[inner[:, 0] > 1e-3]
    inner = np.vstack([[0.0, foot_h + t], inner])
    rim_o, rim_i = outer[-1], inner[-1]
    if get_str(params, "rim_style") == "round":
        centre = (rim_o + rim_i) / 2
        a0 = np.arctan2(*(rim_o - centre)[::-1])
        rim = arc(centre, t / 2, a0, a0 + np.pi, 9)[1:-1]
    else:
        rim = np.empty((0, 2))
    pts = [outer[1:]]
    if has_foot:
        # a foot ring below the base, under the flat bottom or the low wall (y <= 0.2 depth)
        r_low = float(
            np.interp(0.2 * get_float(params, "depth"), outer[:, 1] - foot_h, outer[:, 0])
        )
        rf = min(get_float(params, "foot_radius") * float(outer[-1, 0]), r_low)
        fw = min(get_float(params, "foot_width") * t, 0.5 * rf)
        keep = outer[1:, 0] > rf + 1e-6
        fh = foot_h
        foot = np.array(
            [
                [rf - fw, fh],
                [rf - fw, 0.25 * fw],
                [rf - 0.75 * fw, 0.0],
                [rf - 0.25 * fw, 0.0],
                [rf, 0.25 * fw],
                [rf, fh],
            ]
        )
        pts = [foot, outer[1:][keep]]
    profile = np.vstack([[[0.0, foot_h]], *pts, rim, inner[::-1]])
    return loft(profile, SECTIONS)
