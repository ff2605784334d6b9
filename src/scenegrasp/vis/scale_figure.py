"""One object decoded at several metric scales (the paper's Fig. 4), as one PNG.

The shape-grasp auto-encoder encodes a canonical point cloud once and decodes the embedding at
each scale: the decoded points and their grasps change with the scale (a mug that fits the
gripper at 10 cm has no graspable rim at 35 cm). Each panel shows the predicted points in metres
(all panels share one metric box, so the sizes compare), green where the predicted grasp success
is at least ``threshold``, red elsewhere, and the ``n_grasps`` most confident decoded grasps
(spread apart by a greedy spacing rule) as Panda gripper outlines
(:func:`scenegrasp.vis.render.gripper_skeleton` placed with :func:`scenegrasp.gripper.grasp_pose`
at the decoded width). The figure is drawn with matplotlib (Agg, no pyplot state) at an exact
pixel size, :func:`scale_figure_size`, and written atomically.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch import Tensor

from scenegrasp.gripper import PandaGripper, grasp_pose, transform_points
from scenegrasp.utils.io import atomic_path
from scenegrasp.vis.render import GRASP_FAIL_COLOR, GRASP_SUCCESS_COLOR, gripper_skeleton

__all__ = ["decode_at_scales", "scale_figure_size", "select_grasps", "write_scale_figure"]

DPI = 100
PAD = 10
TITLE_H = 40
CAPTION_H = 36
LEGEND_H = 30
GRIPPER_COLOR = (1.0, 0.72, 0.0)


def scale_figure_size(n_scales: int, panel_size: int = 320) -> tuple[int, int]:
    """(width, height) in pixels of a figure with ``n_scales`` panels of ``panel_size`` px."""
    if n_scales < 1:
        raise ValueError(f"need at least one scale, got {n_scales}")
    return (n_scales * panel_size + 2 * PAD, TITLE_H + panel_size + CAPTION_H + LEGEND_H)


def _network(model: Any) -> Any:
    """The auto-encoder inside ``model`` (a ShapeGraspAE, or a module holding one as ``.model``)."""
    if hasattr(model, "encode") and hasattr(model, "decode"):
        return model
    inner = getattr(model, "model", None)
    if inner is not None and hasattr(inner, "encode") and hasattr(inner, "decode"):
        return inner
    raise TypeError(f"expected a ShapeGraspAE (encode/decode), got {type(model).__name__}")


def decode_at_scales(
    model: Any, points: np.ndarray | Tensor, scales: Sequence[float], category: int | None = None
) -> Any:
    """Encode ``points`` (N, 3, canonical) once and decode at each of the S ``scales`` (m).

    ``category``: the object's NOCS class id, needed by a model with a grasp prior.

    Returns:
        the decoder's :class:`~scenegrasp.models.shape_grasp_ae.ShapeGraspOutput` with batch S,
        on the CPU, detached. The model is left in the train/eval mode it was in.
    """
    net = _network(model)
    pts = torch.as_tensor(np.asarray(points, dtype=np.float32) if not isinstance(points, Tensor)
                          else points.detach().float())  # fmt: skip
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
        raise ValueError(f"points must have shape (N, 3) with N >= 1, got {tuple(pts.shape)}")
    s = np.asarray(list(scales), dtype=np.float64).reshape(-1)
    if s.size == 0 or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"scales must be a non-empty list of positive metres, got {list(scales)}")
    param = next(iter(net.parameters()), None)
    device = param.device if param is not None else torch.device("cpu")
    dtype = param.dtype if param is not None else torch.float32
    was_training = net.training
    net.eval()
    try:
        with torch.no_grad():
            embedding = net.encode(pts.to(device, dtype)[None])  # (1, E)
            scale_t = torch.as_tensor(s, device=device, dtype=dtype)
            cat_t = None
            if category is not None:
                cat_t = torch.full((len(s),), int(category), dtype=torch.int64, device=device)
            out = net.decode(embedding.expand(len(s), -1), scale_t, category=cat_t)
    finally:
        net.train(was_training)
    return out.detach().to("cpu")


def select_grasps(points: np.ndarray, prob: np.ndarray, k: int, min_spacing: float) -> np.ndarray:
    """Indices of up to ``k`` points in decreasing ``prob``, each ``min_spacing`` from the others.

    Args:
        points: (N, 3); prob: (N,); min_spacing: in the units of ``points``.
    """
    order = np.argsort(-np.asarray(prob), kind="stable")
    chosen: list[int] = []
    for i in order:
        if len(chosen) >= k:
            break
        if all(np.linalg.norm(points[i] - points[j]) >= min_spacing for j in chosen):
            chosen.append(int(i))
    return np.asarray(chosen, dtype=np.int64)


def _gripper_segments(
    contacts: np.ndarray, approach: np.ndarray, baseline: np.ndarray, width: np.ndarray,
    gripper: PandaGripper,
) -> np.ndarray:  # fmt: skip
    """(G, 4, 2, 3) metric gripper outline segments; degenerate (a parallel to b) grasps dropped."""
    ok = np.linalg.norm(np.cross(approach, baseline), axis=-1) > 1e-6
    if not np.any(ok):
        return np.zeros((0, 4, 2, 3))
    poses = grasp_pose(contacts[ok], approach[ok], baseline[ok], width[ok], d0=gripper.d0)
    seg = gripper_skeleton(width[ok], gripper).reshape(int(ok.sum()), 8, 3)
    return transform_points(poses, seg).reshape(-1, 4, 2, 3)


def write_scale_figure(
    model: Any,
    points: np.ndarray | Tensor,
    scales: Sequence[float],
    path: str | os.PathLike[str],
    *,
    n_grasps: int = 5,
    threshold: float = 0.5,
    title: str | None = None,
    panel_size: int = 320,
    elevation_deg: float = 20.0,
    azimuth_deg: float = 35.0,
    point_size: float = 3.0,
    min_grasp_spacing: float = 0.2,
    gripper: PandaGripper | None = None,
    category: int | None = None,
) -> Path:
    """Decode one object at several scales and draw it as the paper's Fig. 4; see the module doc.

    Args:
        model: a ShapeGraspAE (or a module with one as ``.model``), any device.
        points: (N, 3) input point cloud in the canonical frame (unit bounding-box diagonal).
        scales: S metric scales (bounding-box diagonal, m), one panel each.
        path: output ``.png`` (parent folders are created; replaced atomically).
        n_grasps: gripper outlines per panel (the most confident grasps, spread apart).
        threshold: grasp-success probability from which a point is drawn green.
        title: heading (default: "decoded at S scales").
        panel_size: panel side in pixels; the PNG is :func:`scale_figure_size` large.
        min_grasp_spacing: spacing of the drawn grasps, in canonical units (x scale in metres).
        category: the object's NOCS class id (needed by a model with a grasp prior).
    Returns:
        the written path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.axes3d import Axes3D

    if panel_size < 64:
        raise ValueError(f"panel_size must be at least 64 px, got {panel_size}")
    gripper = gripper or PandaGripper()
    scales = [float(s) for s in scales]
    out = decode_at_scales(model, points, scales, category)
    pred = out.points.numpy().astype(np.float64)  # (S, N, 3) canonical
    prob = out.grasp_prob.numpy()
    approach = out.approach.numpy().astype(np.float64)
    baseline = out.baseline.numpy().astype(np.float64)
    width = out.width.numpy().astype(np.float64)

    panels = []
    for k, s in enumerate(scales):
        metric = pred[k] * s
        idx = select_grasps(pred[k], prob[k], max(n_grasps, 0), min_grasp_spacing)
        segs = _gripper_segments(metric[idx], approach[k, idx], baseline[k, idx], width[k, idx],
                                 gripper) if len(idx) else np.zeros((0, 4, 2, 3))  # fmt: skip
        panels.append((metric, prob[k] >= threshold, segs, metric[idx]))
    extent = [np.abs(m).max() for m, *_ in panels] + [
        np.abs(sg).max() for _, _, sg, _ in panels if sg.size
    ]
    half = float(max(extent)) * 1.02 if extent and max(extent) > 0 else 1.0

    width_px, height_px = scale_figure_size(len(scales), panel_size)
    fig = Figure(figsize=(width_px / DPI, height_px / DPI), dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    fig.text(0.5, 1 - (TITLE_H / 2) / height_px, title or f"decoded at {len(scales)} scales",
             ha="center", va="center", fontsize=12, fontweight="bold", color="#222222")  # fmt: skip
    green, red = np.asarray(GRASP_SUCCESS_COLOR), np.asarray(GRASP_FAIL_COLOR)
    for k, (s, (metric, ok, segs, contacts)) in enumerate(zip(scales, panels)):
        x0 = PAD + k * panel_size
        ax = cast(Axes3D, fig.add_axes(
            (x0 / width_px, 1 - (TITLE_H + panel_size) / height_px,
             panel_size / width_px, panel_size / height_px),
            projection="3d",
        ))  # fmt: skip
        colors = np.where(ok[:, None], green, red)
        ax.scatter(metric[:, 0], metric[:, 1], metric[:, 2], c=colors, s=point_size,
                   depthshade=False, linewidths=0)  # fmt: skip
        for seg in segs:
            for a, b in seg:
                ax.plot(*zip(a, b), color=GRIPPER_COLOR, linewidth=1.4)
        if len(contacts):
            ax.scatter(contacts[:, 0], contacts[:, 1], contacts[:, 2], color=GRIPPER_COLOR,
                       s=point_size * 6, depthshade=False, edgecolors="#5a4000")  # fmt: skip
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_zlim(-half, half)
        ax.set_box_aspect((1, 1, 1), zoom=1.25)
        ax.view_init(elev=elevation_deg, azim=azimuth_deg, vertical_axis="y")
        ax.set_axis_off()
        fig.text(
            (x0 + panel_size / 2) / width_px,
            1 - (TITLE_H + panel_size + 4) / height_px,
            f"scale {s * 100:.1f} cm   graspable {ok.mean():.0%}",
            ha="center", va="top", fontsize=9, color="#333333",
        )  # fmt: skip
    handles = [
        Patch(
            facecolor=GRASP_SUCCESS_COLOR, edgecolor="none", label=f"grasp success >= {threshold:g}"
        ),
        Patch(facecolor=GRASP_FAIL_COLOR, edgecolor="none", label="predicted not graspable"),
        Line2D([], [], color=GRIPPER_COLOR, label=f"top {n_grasps} decoded grasps"),
    ]
    fig.legend(handles=handles, loc="center", ncol=len(handles), frameon=False, fontsize=9,
               bbox_to_anchor=(0.5, (LEGEND_H / 2) / height_px))  # fmt: skip

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, facecolor="white")
    return path
