"""Procedural laptops: a base slab and a lid slab joined at a hinge, opened 60-130 degrees.

Family: netbook to wide 17" proportions, thin to chunky bases, lids a little shallower or as deep
as the base, rounded plan corners, barrel / two-knuckle / hidden hinges, keyboard and trackpad
recesses in the base, a screen recess in the lid. Units: base width 1 before canonicalisation.

Frame: the base lies in the xz plane with its underside at y = 0 (keyboard side up), width along
x, the hinge runs along x at the back (-z) edge; the lid rises from the hinge by the opening
angle (angle between base and lid) and its screen faces +z, towards the user in front.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from ._params import ParamSampler, ParamValue, get_float, get_str
from ._shapes import difference, rounded_cylinder, rounded_slab, union

HINGE_STYLES = ("barrel", "knuckles", "hidden")


def sample(ps: ParamSampler) -> None:
    """Draw laptop parameters into ``ps.params`` (lengths in units of the base width)."""
    ps.uniform("depth", 0.6, 0.78)  # base depth (z) / width
    ps.uniform("base_thickness", 0.04, 0.08)
    ps.uniform("lid_thickness", 0.024, 0.04)
    ps.uniform("lid_depth", 0.9, 1.0)  # / base depth
    # / base width; kept below 1 so that lid and base sides are never coplanar (booleans)
    ps.uniform("lid_width", 0.96, 0.995)
    ps.uniform("corner_radius", 0.01, 0.05)
    ps.uniform("edge_radius", 0.2, 0.45)  # / thickness
    ps.uniform("opening_deg", 60.0, 130.0)
    ps.choice("hinge_style", HINGE_STYLES, p=[0.4, 0.35, 0.25])
    ps.uniform("hinge_radius", 0.55, 0.75)  # / lid thickness
    ps.flag("keyboard_recess", 0.7)
    ps.flag("trackpad_recess", 0.6)
    ps.flag("screen_recess", 0.7)


def _lid_transform(alpha: float, y_axis: float, z_axis: float) -> np.ndarray:
    """Rotate the closed lid (lying on the base, pointing +z from the hinge) open by ``alpha``.

    Rotation about +x by -alpha maps +z to (0, sin a, cos a): the lid direction, and the closed
    lid's screen normal -y to (0, -cos a, sin a): towards +z for a = 90 degrees.
    """
    c, s = np.cos(alpha), np.sin(alpha)
    m = np.eye(4)
    m[1:3, 1:3] = [[c, s], [-s, c]]
    m[1:3, 3] = [y_axis, z_axis]
    return m


def build(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Laptop solid (not canonicalised) in the frame described in the module docstring."""
    w = 1.0
    d = get_float(params, "depth")
    tb = get_float(params, "base_thickness")
    alpha = np.deg2rad(get_float(params, "opening_deg"))
    ld = get_float(params, "lid_depth") * d
    lw = get_float(params, "lid_width") * w
    # the lid is a plate: keep it >= 2 % of the bbox diagonal thick, so that even under the
    # screen recess (a quarter of it) 1.5 % is left for the labeller's rays and SDF grid
    height = tb + ld * np.sin(alpha)
    reach = d + max(0.0, -ld * np.cos(alpha))
    diag = float(np.sqrt(w**2 + height**2 + reach**2))
    tl = max(get_float(params, "lid_thickness"), 0.02 * diag)
    rc = get_float(params, "corner_radius")
    fe = get_float(params, "edge_radius")

    base = rounded_slab([w, tb, d], rc, fe * tb, center=[0.0, tb / 2, 0.0])
    cut_base = []
    eps = 0.01 * tb
    if int(params.get("keyboard_recess", 0)) == 1:
        kd = 0.2 * tb
        ext = [0.86 * w, kd + eps, 0.36 * d]
        centre = [0.0, tb - kd / 2 + eps / 2, -d / 2 + 0.1 * d + ext[2] / 2]
        cut_base.append(rounded_slab(ext, 0.01, 0.0, centre))
    if int(params.get("trackpad_recess", 0)) == 1:
        pd = 0.1 * tb
        ext = [0.3 * w, pd + eps, 0.28 * d]
        centre = [0.0, tb - pd / 2 + eps / 2, d / 2 - 0.08 * d - ext[2] / 2]
        cut_base.append(rounded_slab(ext, 0.015, 0.0, centre))
    base = difference(base, cut_base)

    # lid built closed (local frame: hinge axis = x axis, pointing +z, screen side -y)
    lid = rounded_slab([lw, tl, ld], rc, fe * tl, center=[0.0, 0.0, ld / 2 - tl / 2])
    if int(params.get("screen_recess", 0)) == 1:
        sd = 0.25 * tl
        bezel = 0.04 * w
        ext = [lw - 2 * bezel, sd + eps, ld - 2.2 * bezel - tl / 2]
        centre = [0.0, -tl / 2 + sd / 2 - eps / 2, ld / 2 - tl / 2 + 0.1 * bezel]
        lid = difference(lid, [rounded_slab(ext, 0.01, 0.0, centre)])
    y_axis, z_axis = tb + tl / 2, -d / 2 + tl / 2
    lid.apply_transform(_lid_transform(alpha, y_axis, z_axis))

    parts = [base, lid]
    style = get_str(params, "hinge_style")
    rh = min(get_float(params, "hinge_radius") * tl * 1.6, 0.8 * tb)
    if style == "barrel":
        length = 0.7 * w
        parts.append(
            rounded_cylinder(rh, length, [-length / 2, y_axis, z_axis], [1, 0, 0], 0.3 * rh, 32)
        )
    elif style == "knuckles":
        length = 0.12 * w
        for xc in (-0.33 * w, 0.33 * w):
            origin = [xc - length / 2, y_axis, z_axis]
            parts.append(rounded_cylinder(rh, length, origin, [1, 0, 0], 0.3 * rh, 32))
    return union(parts)
