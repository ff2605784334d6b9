"""Procedural cans: one lathe solid from a filleted corner outline.

Family: tall soda and slim energy-drink cans (necked, tapered top with a recessed lid, domed
bottom on a foot ring and a tapered bottom), food cans (double seams at both ends that stand
proud of the body, optional beading ribs), wide flat tuna cans and paint cans (stepped lid).
Units: body radius 1 before canonicalisation. Symmetry axis y, base at y = 0.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from ._params import ParamSampler, ParamValue, get_float, get_str
from ._shapes import fillet_polyline, loft

SECTIONS = 64
STYLES = ("soda", "slim", "food", "tuna", "paint")
_ASPECT = {  # height / diameter
    "soda": (1.6, 2.1),
    "slim": (2.2, 3.0),
    "food": (1.0, 1.6),
    "tuna": (0.28, 0.55),
    "paint": (0.85, 1.25),
}


def sample(ps: ParamSampler) -> None:
    """Draw can parameters into ``ps.params`` (lengths in units of the body radius)."""
    style = ps.choice("style", STYLES, p=[0.3, 0.15, 0.25, 0.15, 0.15])
    ps.uniform("aspect", *_ASPECT[style])
    ps.uniform("rim_width", 0.04, 0.08)
    if style in ("soda", "slim"):
        ps.uniform("neck_height", 0.12, 0.35)
        ps.uniform("top_radius", 0.78, 0.9)
        ps.uniform("lid_recess", 0.05, 0.12)
        ps.uniform("dome_height", 0.1, 0.3)
        ps.uniform("foot_radius", 0.68, 0.85)
        ps.uniform("bottom_taper", 0.08, 0.22)
    else:
        ps.uniform("seam_radius", 1.015, 1.05)
        ps.uniform("seam_height", 0.04, 0.1)
        ps.uniform("lid_recess", 0.03, 0.1)
        if style == "food":
            ps.integer("ribs", 0, 7)
            ps.uniform("rib_depth", 0.01, 0.025)
        if style == "paint":
            ps.uniform("lid_step", 0.06, 0.14)  # width of the lid's raised ring


def _rim_width(params: Mapping[str, ParamValue], h: float) -> float:
    """The lid rim is a thin ring around the recessed lid: keep it >= 1.5 % of the diagonal."""
    diag = float(np.sqrt(8.0 + h**2))  # body radius 1
    return max(get_float(params, "rim_width"), 0.015 * diag)


def _necked_outline(params: Mapping[str, ParamValue], h: float) -> tuple[np.ndarray, list]:
    """Corner outline and fillet radii of a drinks can (domed base, necked top)."""
    rf = get_float(params, "foot_radius")
    dome = get_float(params, "dome_height")
    taper = get_float(params, "bottom_taper")
    neck = get_float(params, "neck_height")
    rt = get_float(params, "top_radius")
    rim = _rim_width(params, h)
    recess = get_float(params, "lid_recess")
    rr = np.linspace(0.0, 0.85 * rf, 5)
    dome_pts = np.column_stack([rr, dome * (1.0 - (rr / rf) ** 2) + 0.02])
    corners = [
        *dome_pts,
        [rf, 0.0],
        [1.0, taper],
        [1.0, h - neck],
        [rt, h - 0.25 * neck],
        [rt, h],
        [rt - rim, h],
        [rt - rim, h - recess],
        [0.0, h - recess],
    ]
    radii = [0.0] * 4 + [0.06, 0.3, 0.25, 0.15, 0.3 * rim, 0.3 * rim, 0.4 * recess]
    return np.asarray(corners), radii


def _seamed_outline(params: Mapping[str, ParamValue], h: float) -> tuple[np.ndarray, list]:
    """Corner outline and fillet radii of a food / tuna / paint can (seams at both ends)."""
    rs = get_float(params, "seam_radius")
    sh = get_float(params, "seam_height")
    rim = max(_rim_width(params, h), rs - 1.0 + 0.03)  # the lid's countersink lies inside the body
    recess = min(get_float(params, "lid_recess"), 0.2 * h)
    sh = min(sh, 0.2 * h)
    bottom = [[0.0, recess], [rs - rim, recess], [rs - rim, 0.0], [rs, 0.0], [rs, sh], [1.0, sh]]
    radii = [0.4 * recess, 0.3 * rim, 0.3 * rim, 0.4 * sh, 0.0]
    wall: list[list[float]] = []
    ribs = int(params.get("ribs", 0))
    if ribs > 0:
        depth = get_float(params, "rib_depth")
        y = np.linspace(1.5 * sh, h - 1.5 * sh, 8 * ribs + 1)
        s = (y - y[0]) / (y[-1] - y[0])
        r = 1.0 - depth * np.sin(np.pi * ribs * s) ** 2
        wall = np.column_stack([r, y]).tolist()
    radii += [0.0] * len(wall)
    top = [[1.0, h - sh], [rs, h - sh], [rs, h], [rs - rim, h], [rs - rim, h - recess]]
    radii += [0.0, 0.4 * sh, 0.3 * rim, 0.3 * rim, 0.4 * recess]
    if get_str(params, "style") == "paint":
        step = get_float(params, "lid_step")
        r_in = rs - rim - step
        top += [[r_in, h - recess], [r_in, h - 0.35 * recess]]
        radii += [0.3 * recess, 0.3 * recess]
    top += [[0.0, top[-1][1]]]
    return np.asarray(bottom + wall + top), radii


def build(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Can solid (not canonicalised), base at y = 0, symmetry axis y."""
    h = 2.0 * get_float(params, "aspect")
    if get_str(params, "style") in ("soda", "slim"):
        corners, radii = _necked_outline(params, h)
    else:
        corners, radii = _seamed_outline(params, h)
    return loft(fillet_polyline(corners, radii, n_arc=5), SECTIONS)
