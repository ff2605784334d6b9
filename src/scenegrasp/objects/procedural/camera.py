"""Procedural cameras: a rounded body with a lens barrel, a grip and top details, unioned.

Family: compact point-and-shoots (thin body, short retracted lens, flash), mirrorless and DSLR
bodies (hand grip, viewfinder hump with hot shoe, mode dial, longer multi-ring lenses) and boxy
action cameras. Lens barrels are 1-3 stacked cylinders of varied radius and length with a
recessed front element. Units: body width 1 before canonicalisation.

Frame: body width along x, base at y = 0, top details (shutter button, dial, hump, flash) on +y,
lens axis along +z (pointing at the subject), grip on the -x side of the front: the
photographer, behind the camera looking along +z, has -x on the right hand.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from ._params import ParamSampler, ParamValue, get_float, get_str
from ._shapes import difference, hull, rounded_cylinder, rounded_slab, union

STYLES = ("compact", "mirrorless", "dslr", "action")
_RANGES = {  # body height / width, body depth / width, lens radius / height, lens length / width
    "compact": ((0.55, 0.68), (0.2, 0.32), (0.26, 0.4), (0.05, 0.18)),
    "mirrorless": ((0.6, 0.72), (0.28, 0.4), (0.3, 0.42), (0.18, 0.45)),
    "dslr": ((0.7, 0.82), (0.42, 0.58), (0.32, 0.42), (0.3, 0.6)),
    "action": ((0.65, 0.85), (0.35, 0.55), (0.2, 0.32), (0.05, 0.15)),
}


def sample(ps: ParamSampler) -> None:
    """Draw camera parameters into ``ps.params`` (lengths in units of the body width)."""
    style = ps.choice("style", STYLES, p=[0.3, 0.25, 0.3, 0.15])
    hr, dr, lr, ll = _RANGES[style]
    ps.uniform("height", *hr)
    ps.uniform("depth", *dr)
    ps.uniform("corner_radius", 0.03, 0.12)  # vertical body edges
    ps.uniform("edge_radius", 0.1, 0.35)  # top / bottom body edges, / depth
    ps.uniform("lens_radius", *lr)
    ps.uniform("lens_length", *ll)
    ps.integer("lens_rings", 1, 3)
    ps.uniform("lens_taper", 0.8, 1.12)  # radius of the last ring / first ring
    # sideways offset of the lens axis from the body centre, positive towards the grip side
    ps.uniform("lens_offset", -0.2 if style in ("compact", "action") else -0.06, 0.04)
    ps.uniform("lens_y", 0.42, 0.52)  # / height
    grip_p = {"compact": 0.5, "mirrorless": 0.85, "dslr": 1.0, "action": 0.0}[style]
    if ps.flag("has_grip", grip_p):
        ps.uniform("grip_width", 0.16, 0.26)
        lo, hi = (0.04, 0.1) if style == "compact" else (0.1, 0.26)
        ps.uniform("grip_depth", lo, hi)
    hump_p = {"compact": 0.0, "mirrorless": 0.7, "dslr": 1.0, "action": 0.0}[style]
    if ps.flag("has_hump", hump_p):
        ps.uniform("hump_height", 0.14, 0.3)  # / height
        ps.uniform("hump_width", 0.22, 0.36)
    ps.flag("has_flash", 0.6 if style == "compact" else 0.15)
    ps.flag("has_dial", 0.3 if style in ("compact", "action") else 0.8)
    ps.uniform("button_radius", 0.03, 0.06)


def build(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Camera solid (not canonicalised) in the frame described in the module docstring."""
    w = 1.0
    h = get_float(params, "height")
    d = get_float(params, "depth")
    style = get_str(params, "style")
    rc = min(get_float(params, "corner_radius"), 0.45 * d)
    fe = get_float(params, "edge_radius") * d
    body = rounded_slab([w, h, d], rc, fe, [0.0, h / 2, 0.0])
    parts = [body]
    cuts = []

    # grip on the +x side of the front face (mirrored to -x at the end)
    x_grip_in = w / 2
    grip_volume, grip_z, grip_front = 0.0, 0.0, d / 2
    if int(params.get("has_grip", 0)) == 1:
        gw = get_float(params, "grip_width")
        gd = get_float(params, "grip_depth")
        gh = 0.94 * h if style != "compact" else 0.7 * h
        centre = [w / 2 - gw / 2 - 0.02, gh / 2 + 0.005, d / 2 + gd / 2 - 0.3 * gd]
        ext = [gw, gh, 1.3 * gd]
        parts.append(rounded_slab(ext, 0.45 * min(gw, ext[2]), 0.25 * ext[2], centre))
        x_grip_in = w / 2 - gw - 0.02
        grip_volume, grip_z, grip_front = gw * gh * ext[2], centre[2], centre[2] + ext[2] / 2

    # lens: stacked rings along +z from the front face, radius kept clear of base, top and grip
    xl = get_float(params, "lens_offset")
    yl = get_float(params, "lens_y") * h
    margin = 0.04 * h
    r_max = min(yl - margin, h - yl - margin, x_grip_in - xl - 0.02, xl + w / 2 - 0.03)
    r1 = min(get_float(params, "lens_radius") * h, r_max)
    n_rings = int(params["lens_rings"])
    taper = get_float(params, "lens_taper")
    radii = r1 * np.linspace(1.0, taper, n_rings)
    radii = np.minimum(radii, r_max)
    if n_rings > 1:
        radii[0] = min(radii[0] * 1.08, r_max)  # the mount ring is a bit wider
    for k in range(1, n_rings):
        # neighbouring rings differ by >= 5 %: near-coincident coaxial walls trouble the boolean
        if abs(radii[k] - radii[k - 1]) < 0.05 * radii[k - 1]:
            radii[k] = 0.93 * radii[k - 1]
    # the lens stands proud of the grip, but not so far that the camera tips onto it
    min_length = grip_front - d / 2 + 0.03
    support = d / 2 - min(fe, 0.8 * rc)  # front edge of the flat underside
    length = max(get_float(params, "lens_length"), min_length)
    while length > min_length:
        lens_volume = np.pi * np.mean(radii**2) * length
        com_z = (lens_volume * (d / 2 + length / 2) + grip_volume * grip_z) / (
            w * h * d + lens_volume + grip_volume
        )
        if com_z <= 0.7 * support:
            break
        length = max(0.9 * length, min_length)
    lengths = np.full(n_rings, length / n_rings)
    z = d / 2 - 0.02 * d
    for k, (r, seg) in enumerate(zip(radii, lengths, strict=True)):
        # each ring turned by a third of a section so coaxial vertices never line up
        phase = k * 2 * np.pi / 48 / 3
        ring = rounded_cylinder(r, seg + 0.02 * d, [xl, yl, z], [0, 0, 1], 0.08 * r, 48, phase)
        parts.append(ring)
        z += seg
    z_front = z + 0.02 * d
    # recessed front element
    r_glass = 0.7 * radii[-1]
    depth = min(0.4 * lengths[-1], 0.3 * r_glass)
    glass_origin = [xl, yl, z_front - depth]
    cuts.append(rounded_cylinder(r_glass, depth + 0.01, glass_origin, [0, 0, 1], 0.0, 40))

    # top details
    if int(params.get("has_hump", 0)) == 1:
        hh = get_float(params, "hump_height") * h
        hw = get_float(params, "hump_width")
        x0 = np.clip(xl, -w / 2 + hw / 2 + 0.05, x_grip_in - hw / 2 - 0.05)
        dh = 0.75 * d
        bottom = np.array(
            [[sx * hw / 2, h - 0.05 * h, sz * dh / 2] for sx in (-1, 1) for sz in (-1, 1)]
        )
        top = np.array(
            [
                [sx * 0.55 * hw / 2, h + hh, sz * 0.6 * dh / 2 - 0.1 * dh]
                for sx in (-1, 1)
                for sz in (-1, 1)
            ]
        )
        hump = np.vstack([bottom, top])
        hump[:, 0] += x0
        parts.append(hull(hump))
        # hot shoe on the hump
        shoe = [0.5 * 0.55 * hw, 0.03 * h, 0.45 * dh]
        parts.append(rounded_slab(shoe, 0.01, 0.0, [x0, h + hh + 0.012 * h, -0.1 * dh]))
    rb = get_float(params, "button_radius")
    xb = (x_grip_in + w / 2) / 2 if int(params.get("has_grip", 0)) == 1 else 0.35 * w
    zb = d / 2 - fe - 1.1 * rb  # on the flat part of the top, clear of the rounded edge
    parts.append(rounded_cylinder(rb, 0.04 * h + 0.02, [xb, h - 0.02, zb], [0, 1, 0], 0.3 * rb, 24))
    if int(params.get("has_dial", 0)) == 1:
        rd = 1.7 * rb
        xd = -w / 2 + rd + 0.08 if style != "dslr" else xb - 2.2 * rd
        xd = min(xd, xb - rb - rd - 0.02)
        parts.append(
            rounded_cylinder(
                rd, 0.05 * h + 0.02, [xd, h - 0.02, -0.05 * d], [0, 1, 0], 0.15 * rd, 32
            )
        )
    if int(params.get("has_flash", 0)) == 1:
        fw, fh, fd = 0.18 * w, 0.08 * h, 0.6 * d
        centre = [-w / 2 + fw / 2 + 0.06, h + fh / 2 - 0.02, 0.1 * d]
        parts.append(rounded_slab([fw, fh + 0.04, fd], 0.02, 0.3 * fh, centre))
    mesh = difference(union(parts), cuts)
    # built with the grip at +x; mirror x so it sits under the photographer's right hand
    # (trimesh re-winds the faces of a reflected mesh, so it stays outward-facing)
    mesh.apply_transform(np.diag([-1.0, 1.0, 1.0, 1.0]))
    return mesh
