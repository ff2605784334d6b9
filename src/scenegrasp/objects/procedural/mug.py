"""Procedural mugs: a hollow lathe body (real cavity, rounded rim) with a swept-tube handle.

Family: straight, tapered (narrower base), flared-base and barrel bodies; espresso cups to tall
mugs; wall thickness 3-8 % of the height (and >= 1.6 % of the bbox diagonal); flat or recessed
base; round (torus-segment), D-shaped, square-ish and ear-shaped handles of varied size, height
and cross-section. The handle is trimmed at the wall's mid-surface before the union, so it joins
the wall without a stub in the cavity. Units: body radius about 1 before canonicalisation.
Symmetry axis of the body y, base at y = 0, opening up, handle towards +x (in the z = 0 plane).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from ._params import ParamSampler, ParamValue, get_float, get_str
from ._shapes import arc, difference, fillet_polyline, loft, sweep_tube, union

SECTIONS = 64
BODY_STYLES = ("straight", "tapered", "flared", "barrel")
HANDLE_STYLES = ("round", "D", "square", "ear")


def sample(ps: ParamSampler) -> None:
    """Draw mug parameters into ``ps.params`` (lengths in units of the top body radius)."""
    style = ps.choice("body_style", BODY_STYLES, p=[0.35, 0.3, 0.1, 0.25])
    if style == "tapered":
        ps.uniform("taper", 0.72, 0.95)  # base radius / top radius
    elif style == "flared":
        ps.uniform("taper", 1.05, 1.18)
    elif style == "barrel":
        ps.uniform("bulge", 0.05, 0.14)
    ps.uniform("height", 1.3, 3.0)  # / top radius (H/D 0.65 - 1.5)
    ps.uniform("wall", 0.03, 0.08)  # / height
    ps.uniform("bottom_thickness", 1.0, 2.0)  # / wall
    ps.uniform("bottom_fillet", 0.05, 0.2)
    ps.flag("base_recess", 0.4)
    ps.choice("handle_style", HANDLE_STYLES, p=[0.3, 0.35, 0.2, 0.15])
    ps.uniform("handle_span", 0.45, 0.8)  # vertical extent / height
    ps.uniform("handle_centre", 0.42, 0.58)  # height of its centre / height
    ps.uniform("handle_reach", 0.45, 0.9)  # how far it stands out / top radius
    ps.uniform("handle_thickness", 0.04, 0.07)  # tube radius in the xy plane / height ...
    ps.uniform("handle_aspect", 1.0, 1.8)  # ... times this across (z); flat ribbons > 1


def _body_radius(params: Mapping[str, ParamValue], s: np.ndarray) -> np.ndarray:
    """Outer body radius at relative height s in [0, 1] (1 at the rim)."""
    style = get_str(params, "body_style")
    if style in ("tapered", "flared"):
        k = get_float(params, "taper")
        return k + (1.0 - k) * s
    if style == "barrel":
        b = get_float(params, "bulge")
        return 1.0 + b * np.sin(np.pi * s)
    return np.ones_like(s)


def _dims(params: Mapping[str, ParamValue]) -> tuple[float, float, float]:
    """Height, wall thickness and bottom thickness."""
    h = get_float(params, "height")
    r_max = float(_body_radius(params, np.linspace(0, 1, 33)).max())
    reach = get_float(params, "handle_reach")
    diag = float(np.sqrt(h**2 + (2 * r_max + reach) ** 2 + (2 * r_max) ** 2))
    wall = max(get_float(params, "wall") * h, 0.016 * diag)
    wall = min(wall, 0.2)  # keep a cavity for thick walls on small radii
    return h, wall, get_float(params, "bottom_thickness") * wall


def _body(params: Mapping[str, ParamValue]) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray]:
    """Hollow body; also the (r, y) wall samples of its outer and mid surfaces."""
    h, wall, tb = _dims(params)
    fb = get_float(params, "bottom_fillet") * float(_body_radius(params, np.zeros(1))[0])
    s = np.linspace(0.0, 1.0, 33)
    r = _body_radius(params, s)
    y = s * (h - wall / 2)
    outer = np.column_stack([r, y])
    mid = np.column_stack([r - wall / 2, y])
    # base: the outer bottom edge is filleted; an optional recess leaves a standing ring
    base = [[0.0, 0.0]]
    r0 = float(r[0])
    if int(params.get("base_recess", 0)) == 1:
        depth = 0.45 * tb
        ring_in = 0.75 * r0
        base = [[0.0, depth], [ring_in - depth, depth], [ring_in, 0.0]]
    fil_pts = np.array([*base, [r0, 0.0], *outer[6:9]])
    fil = fillet_polyline(fil_pts, [0.0] * (len(base) - 1) + [fb, 0.0, 0.0], n_arc=6)
    outer_side = np.vstack([fil[:-3], outer[6:]])
    # rim: a half circle across the wall
    centre = np.array([r[-1] - wall / 2, h - wall / 2])
    rim = arc(centre, wall / 2, 0.0, np.pi, 9)[1:-1]
    # inner wall, inner bottom (filleted), down to the axis
    inner = np.column_stack([r - wall, y])[::-1]
    inner = inner[inner[:, 1] > tb + 1e-9]
    fi = min(1.5 * wall, 0.5 * float(inner[-1, 0]))
    corner = np.array([inner[-1], [float(r[0]) - wall, tb], [0.0, tb]])
    inner_base = fillet_polyline(corner, [fi], n_arc=6)[1:]
    profile = np.vstack([outer_side, rim, inner, inner_base])
    return loft(profile, SECTIONS), outer, mid


def _handle_path(params: Mapping[str, ParamValue], mid: np.ndarray) -> np.ndarray:
    """Handle centre line in the z = 0 plane, (K, 3), attached at the wall's mid-surface and
    running on into the cavity (that part is cut off before the union)."""
    h, _, _ = _dims(params)
    style = get_str(params, "handle_style")
    span = get_float(params, "handle_span") * h
    a = get_float(params, "handle_thickness") * h
    yc = get_float(params, "handle_centre") * h
    # keep the tube inside the body's height, below the rim and above the base
    span = min(span, 2 * (min(yc, h - yc) - 1.3 * a))
    y_top, y_bot = yc + span / 2, yc - span / 2
    x_top = float(np.interp(y_top, mid[:, 1], mid[:, 0]))
    x_bot = float(np.interp(y_bot, mid[:, 1], mid[:, 0]))
    r_mid = float(np.interp(yc, mid[:, 1], mid[:, 0]))
    x_out = r_mid + get_float(params, "handle_reach")
    if style == "round":
        # a circular arc (torus segment) through both attachment points and the outermost
        # point; a far reach makes the circle bulge above and below the attachment points, so
        # the reach is shortened until the tube stays between the base and the rim
        p1, p3 = np.array([x_top, y_top]), np.array([x_bot, y_bot])
        for _ in range(30):
            centre = _circumcentre(p1, np.array([x_out, yc]), p3)
            rad = float(np.linalg.norm(p1 - centre))
            a1 = np.arctan2(*(p1 - centre)[::-1])
            a3 = np.arctan2(*(p3 - centre)[::-1])
            if a3 > a1:
                a3 -= 2 * np.pi
            pts = arc(centre, rad, a1, a3, 40)
            if pts[:, 1].max() + 1.3 * a <= h and pts[:, 1].min() - 1.3 * a >= 0.0:
                break
            x_out = r_mid + 0.85 * (x_out - r_mid)
    else:
        corner_r = {"D": 0.42, "square": 0.18, "ear": 0.3}[style] * span
        top_out = x_out + (0.25 * (x_out - r_mid) if style == "ear" else 0.0)
        bot_out = x_out - (0.2 * (x_out - r_mid) if style == "ear" else 0.0)
        corners = np.array([[x_top, y_top], [top_out, y_top], [bot_out, y_bot], [x_bot, y_bot]])
        radii = [corner_r, corner_r * (0.6 if style == "ear" else 1.0)]
        radii = [max(rr, 1.6 * a) for rr in radii]
        pts = fillet_polyline(corners, radii, n_arc=12)
    # run both ends on into the cavity so that the mid-surface cut goes through the whole tube
    ext = 0.5 * float(mid[:, 0].min())
    t0 = (pts[0] - pts[1]) / np.linalg.norm(pts[0] - pts[1])
    t1 = (pts[-1] - pts[-2]) / np.linalg.norm(pts[-1] - pts[-2])
    pts = np.vstack([pts[0] + ext * t0, pts, pts[-1] + ext * t1])
    return np.column_stack([pts, np.zeros(len(pts))])


def _circumcentre(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """Centre of the circle through three 2D points."""
    ax, ay = p1
    bx, by = p2
    cx, cy = p3
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    ux = (
        (ax**2 + ay**2) * (by - cy) + (bx**2 + by**2) * (cy - ay) + (cx**2 + cy**2) * (ay - by)
    ) / d
    uy = (
        (ax**2 + ay**2) * (cx - bx) + (bx**2 + by**2) * (ax - cx) + (cx**2 + cy**2) * (bx - ax)
    ) / d
    return np.array([ux, uy])


def build(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Mug solid (not canonicalised): base at y = 0, body axis y, handle towards +x."""
    h, _, _ = _dims(params)
    body, _, mid = _body(params)
    path = _handle_path(params, mid)
    a = get_float(params, "handle_thickness") * h
    b = a * get_float(params, "handle_aspect")
    # half-step phases keep the vertices of tube and cutter off the z = 0 plane they are both
    # mirror symmetric about: structural coincidences there give sliver faces in the booleans
    tube = sweep_tube(path, a, b, sections=20, phase=np.pi / 20)
    # the tube ends on the wall's mid-surface; cut whatever of it lies inside that surface so
    # the union meets the wall without leaving a stub in the cavity
    inside = mid[mid[:, 1] > 1e-9]
    cutter_prof = np.vstack(
        [[[0.0, -1.0]], [[inside[0, 0], -1.0]], inside, [[inside[-1, 0], h + 1]]]
    )
    cutter_prof = np.vstack([cutter_prof, [[0.0, h + 1.0]]])
    cutter = loft(cutter_prof, SECTIONS, phase=np.pi / SECTIONS)
    handle = difference(tube, [cutter])
    return union([body, handle])
